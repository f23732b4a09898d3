"""Garbage collection of blobs that no row references any more: right after a commit that dropped references
(:func:`schedule_gc`), and a sweep of the whole store for orphans that a killed import or writer left behind
(:func:`sweep_orphans`, ``ditto storage gc``)."""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.blobs import BlobStore
from storage.models import BLOB_COLUMNS

if TYPE_CHECKING:
    from storage.db import Database

__all__ = [
    "referenced",
    "delete_unreferenced",
    "schedule_gc",
    "sweep_orphans",
    "open_store",
    "SweepResult",
    "Removed",
    "StoreUnavailable",
    "DEFAULT_MIN_AGE_S",
]


def referenced(session: Session, shas: Iterable[str]) -> set[str]:
    """The subset of ``shas`` that some blob column still references."""
    wanted = sorted(set(shas))
    found: set[str] = set()
    for start in range(0, len(wanted), 500):
        chunk = wanted[start : start + 500]
        for col in BLOB_COLUMNS:
            found.update(v for v in session.scalars(select(col).where(col.in_(chunk)).distinct()) if v)
    return found


def delete_unreferenced(db: Database, blobs: BlobStore, shas: Iterable[str]) -> int:
    """Delete those of ``shas`` that no row of ``db`` references and no writer in flight claims, checked under the
    store lock (:meth:`BlobStore.delete_unreferenced`); returns how many blobs were removed."""
    return blobs.delete_unreferenced(shas, references=db.referenced_blobs)


def schedule_gc(session: Session, shas: Iterable[str]) -> None:
    """Collect ``shas`` once ``session`` commits (see :class:`storage.db.Database`); dropped on rollback."""
    session.info.setdefault("gc", set()).update(s for s in shas if s)


# -- sweeping orphans ---------------------------------------------------------------------------------------------
DEFAULT_MIN_AGE_S = 3600.0


class StoreUnavailable(RuntimeError):
    """The blob store or the database to sweep is missing, unreachable or not a DITTO store."""


@dataclass(frozen=True)
class Removed:
    """One file a sweep removed (or, in a dry run, would remove): an orphaned blob or a leftover temp file."""

    path: Path
    size: int  # bytes
    kind: Literal["blob", "temp"]


@dataclass
class SweepResult:
    """What :func:`sweep_orphans` removed (``dry_run``: would remove) and what it kept."""

    dry_run: bool
    older_than_s: float
    removed: list[Removed] = field(default_factory=list)
    scanned: int = 0  # blobs looked at
    referenced: int = 0  # blobs older than the guard kept because a row references them
    fresh: int = 0  # blobs and temp files kept because they were written within the guard

    @property
    def bytes_freed(self) -> int:
        return sum(r.size for r in self.removed)


def sweep_orphans(
    db: Database, blobs: BlobStore, *, older_than_s: float = DEFAULT_MIN_AGE_S, dry_run: bool = False
) -> SweepResult:
    """Delete the blobs that no row references and the temp files in ``.tmp``, each only when it was last written
    more than ``older_than_s`` seconds ago (what a killed import or writer leaves behind).

    The age guard keeps a write in progress: an import stores its blobs before it inserts the rows that reference
    them, and storing content that already exists touches that blob (:meth:`BlobStore.put_bytes`); so a blob
    without a row is only removed when nothing has written it for ``older_than_s``, and a write racing with the
    removal is caught by :meth:`BlobStore.delete_if_stale`. Beyond the age guard, a blob a live writer has claimed
    (:mod:`storage.claims`) is kept whatever its age, and the candidates are checked against the database again
    under the store lock, after the claims were read. 0 turns the age guard off.
    With ``dry_run`` nothing is deleted and ``removed`` lists what would be.
    """
    if not older_than_s >= 0:
        raise ValueError(f"older_than_s must be >= 0 seconds, got {older_than_s!r}")
    out = SweepResult(dry_run=dry_run, older_than_s=float(older_than_s))
    now = time.time()
    old: dict[str, int] = {}
    for sha, st in blobs.iter_stats():
        out.scanned += 1
        if now - st.st_mtime > older_than_s:
            old[sha] = int(st.st_size)
        else:
            out.fresh += 1
    with db.read() as s:
        keep = referenced(s, old)
    out.referenced = len(keep)
    cand = sorted(old.keys() - keep)
    for start in range(0, len(cand), 500):  # the store lock is held per chunk: writers wait only that long
        chunk = cand[start : start + 500]
        with blobs.deleting() as claimed:  # a writer in flight (e.g. an import longer than the guard) keeps its own
            live = [sha for sha in chunk if sha not in claimed]
            again = db.referenced_blobs(set(live)) if live else set()  # rows committed since the first look
            out.fresh += len(chunk) - len(live)
            out.referenced += len(again)
            for sha in live:
                if sha in again:
                    continue
                size = old[sha] if dry_run else blobs.delete_if_stale(sha, older_than_s)
                if size is None:
                    out.fresh += 1
                else:
                    out.removed.append(Removed(blobs.path(sha), size, "blob"))
    for p, st in sorted(blobs.iter_tmp()):
        if time.time() - st.st_mtime <= older_than_s:
            out.fresh += 1
            continue
        if not dry_run:
            try:
                p.unlink()
            except FileNotFoundError:
                continue
        out.removed.append(Removed(p, int(st.st_size), "temp"))
    return out


def open_store(blob_dir: str | Path, database_url: str) -> tuple[Database, BlobStore]:
    """The database and blob store to sweep, checked first so that a wrong path or URL cannot look like an empty
    database (which would make every blob an orphan): the blob directory must exist, a SQLite database file
    must exist, and the database must be reachable and hold the tables that reference blobs. Nothing is created
    (but the store's ``.tmp``, ``.claims`` and ``.lock``) or migrated.

    Raises:
        StoreUnavailable: any of these checks fails (the message names the path, or the URL without password).
    """
    from sqlalchemy import inspect
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, SQLAlchemyError

    from storage.db import Database

    root = Path(blob_dir)
    if not root.is_dir():
        raise StoreUnavailable(f"no blob store at {root} (not a directory)")
    try:
        url = make_url(database_url)
    except ArgumentError as exc:
        raise StoreUnavailable(f"not a database URL: {database_url!r} ({exc})") from None
    shown = url.render_as_string(hide_password=True)
    if url.get_backend_name() == "sqlite" and (not url.database or url.database == ":memory:"):
        raise StoreUnavailable(f"{shown}: an in-memory SQLite database references no blobs")
    if url.get_backend_name() == "sqlite" and not Path(str(url.database)).is_file():
        raise StoreUnavailable(f"no SQLite database at {url.database}")
    try:
        db = Database(database_url)
    except (SQLAlchemyError, ImportError) as exc:  # unknown dialect, missing driver
        raise StoreUnavailable(f"cannot open the database {shown}: {exc}") from None
    try:
        tables = set(inspect(db.engine).get_table_names())
    except SQLAlchemyError as exc:
        db.dispose()
        raise StoreUnavailable(f"cannot reach the database {shown}: {getattr(exc, 'orig', None) or exc}") from None
    missing = sorted({str(col.table.name) for col in BLOB_COLUMNS} - tables)  # type: ignore[attr-defined]
    if missing:
        db.dispose()
        raise StoreUnavailable(f"{shown} is not a DITTO Studio database (no table {', '.join(missing)})")
    return db, BlobStore(root)
