"""Database engine and sessions.

Any SQLAlchemy URL works (``sqlite:///…`` by default, ``postgresql+psycopg://…`` for scale-out).
SQLite is configured for concurrent use by the API threads and the worker processes: WAL journal,
foreign keys on, a 30 s busy timeout, and write transactions that start with ``BEGIN IMMEDIATE``
(a deferred transaction that reads first and writes later cannot wait for the lock and fails with
"database is locked"; taking the write lock up front makes it wait instead).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from storage.blobs import BlobStore

__all__ = ["Database", "make_engine", "migrate", "MIGRATIONS_DIR"]

log = logging.getLogger(__name__)
MIGRATIONS_DIR = Path(__file__).parent / "migrations"


def make_engine(url: str, **kwargs: Any) -> Engine:
    """Create an engine; SQLite URLs get WAL, foreign keys, a busy timeout and explicit BEGIN."""
    u = make_url(url)
    if u.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True, **kwargs)
    if u.database and u.database != ":memory:":
        Path(u.database).parent.mkdir(parents=True, exist_ok=True)
    connect_args = {"check_same_thread": False, "timeout": 30.0}
    kwargs.setdefault("pool_size", 20)
    kwargs.setdefault("max_overflow", 40)
    engine = create_engine(url, connect_args=connect_args, **kwargs)

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        # Let SQLAlchemy (not pysqlite) emit BEGIN, so "begin" below decides the transaction mode.
        dbapi_conn.isolation_level = None
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute("PRAGMA busy_timeout=30000")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        mode = conn.get_execution_options().get("sqlite_begin", "DEFERRED")
        conn.exec_driver_sql(f"BEGIN {mode}")

    return engine


def migrate(engine: Engine) -> None:
    """Apply the alembic migrations under ``storage/migrations`` up to head."""
    from alembic import command
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", engine.url.render_as_string(hide_password=False))
    with engine.begin() as conn:
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")


class Database:
    """An engine plus two session factories: ``read()`` and ``write()`` (exclusive on SQLite)."""

    def __init__(self, url: str, *, blobs: BlobStore | None = None, echo: bool = False) -> None:
        self.url = url
        self.blobs = blobs
        if blobs is not None:  # its guarded deletions ask this database which blobs rows reference
            blobs.references = self.referenced_blobs
        self.engine = make_engine(url, echo=echo)
        self.is_sqlite = self.engine.url.get_backend_name() == "sqlite"
        write_bind = self.engine.execution_options(sqlite_begin="IMMEDIATE") if self.is_sqlite else self.engine
        self._read = sessionmaker(bind=self.engine, expire_on_commit=False)
        self._write = sessionmaker(bind=write_bind, expire_on_commit=False)
        for factory in (self._read, self._write):
            event.listen(factory, "after_commit", self._after_commit)
            event.listen(factory, "after_rollback", self._after_rollback)

    @staticmethod
    def on_commit(session: Session, fn: Callable[[], None]) -> None:
        """Call ``fn`` once ``session``'s transaction has committed (e.g. hand a job to the workers)."""
        session.info.setdefault("on_commit", []).append(fn)

    def _after_commit(self, session: Session) -> None:
        for fn in session.info.pop("on_commit", []):
            try:
                fn()
            except Exception:
                log.exception("after-commit callback failed")
        shas = session.info.pop("gc", None)
        if shas and self.blobs is not None:
            try:  # under the store lock: a blob a writer in flight has claimed, or a row references, is kept
                self.blobs.delete_unreferenced(shas, references=self.referenced_blobs)
            except Exception:  # GC is best effort; a leftover blob is harmless
                log.exception("blob garbage collection failed")

    @staticmethod
    def _after_rollback(session: Session) -> None:
        session.info.pop("gc", None)
        session.info.pop("on_commit", None)

    def migrate(self) -> None:
        migrate(self.engine)

    def referenced_blobs(self, shas: set[str]) -> set[str]:
        """Those of ``shas`` that some committed row references, read in a new transaction (a fresh snapshot)."""
        from storage.gc import referenced

        with self.read() as s:
            return referenced(s, shas)

    def fetch_one(self, sql: str, params: Mapping[str, Any]) -> tuple[Any, ...] | None:
        """The first row of one read-only statement (``:name`` parameters), or None: for hot read paths.

        On SQLite it runs on a pooled DBAPI connection in autocommit mode -- a single statement is its own
        consistent snapshot -- which skips the Session/Connection machinery (~20 us instead of ~0.3-0.6 ms
        for the same query through the ORM). Other backends go through a Core connection.
        """
        if self.is_sqlite:
            conn = self.engine.raw_connection()
            try:
                cur = conn.cursor()
                try:
                    cur.execute(sql, params)
                    row = cur.fetchone()
                finally:
                    cur.close()
            finally:
                conn.close()
            return None if row is None else tuple(row)
        with self.engine.connect() as c:
            r = c.execute(text(sql), dict(params)).first()
            return None if r is None else tuple(r)

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A session for reads (deferred transaction; any accidental write still works but may wait)."""
        with self._read() as s:
            yield s

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A session whose transaction takes the write lock up front; commits on success."""
        with self._write() as s:
            try:
                yield s
                s.commit()
            except BaseException:
                s.rollback()
                raise

    def session(self, *, write: bool) -> Session:
        """An unmanaged session (caller commits/closes), used by request dependencies."""
        return (self._write if write else self._read)()

    def dispose(self) -> None:
        self.engine.dispose()
