"""Claims of writers in flight on blobs, and the store lock that makes "check, then delete" atomic against them.

A blob with no row referencing it is either an orphan or a blob a writer has just stored or reused and not yet
committed rows for (an import stores every frame before one transaction inserts its rows). The database cannot
tell the two apart; the claims can. Every writer (:class:`storage.blobs.NewBlobs`) claims a digest **before** it
stores or reuses that blob and drops its claims only **after** its rows are committed (or after it discarded its
blobs). A deleter removes a blob only while it holds the store lock exclusively, after reading the live claims
and **then** asking the database (in that order: a writer drops its claims after its commit, so a claim missing
from the registry means its rows are already visible).

Mechanism (works across processes and threads of one host, and on a shared volume whose ``flock`` is honoured,
e.g. a local disk or NFSv4):

- ``<root>/.lock``: the store lock. Adding a claim holds it shared for one ``write`` (writers do not wait on
  each other); a deleter holds it exclusively while it reads the claims, asks the database and deletes. So a
  claim is either registered before a deleter looks (the blob is kept) or after it finished (the blob is gone
  and the writer stores it anew: its existence check comes after the claim).
- ``<root>/.claims/<pid>-<uuid>``: one file per writer, the digests it claimed, one per line, held under an
  exclusive ``flock`` for as long as the writer lives. A file whose lock a deleter can take belongs to a writer
  that died (or dropped its claims): the deleter removes it, so a killed import holds nothing forever.
"""

from __future__ import annotations

import fcntl
import os
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import BinaryIO

__all__ = ["Claim", "StoreLock", "live_claims"]


class StoreLock:
    """The per-store inter-process lock (``flock`` on ``path``); every acquisition opens its own descriptor, so
    threads of one process exclude each other as processes do."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.touch(exist_ok=True)

    @contextmanager
    def exclusive(self) -> Iterator[None]:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # releases the lock


class Claim:
    """One writer's claims: :meth:`add` registers a digest before the writer stores or reuses that blob,
    :meth:`release` drops them all once the writer's rows are committed. Thread-safe; reusable after release.
    If the object is garbage-collected (or the process dies) without :meth:`release`, its file lock goes and the
    next deleter removes the stale claim file."""

    def __init__(self, claims_dir: Path, lock: StoreLock) -> None:
        self.claims_dir = claims_dir
        self.lock = lock
        self.shas: set[str] = set()
        self.path: Path | None = None
        self._file: BinaryIO | None = None
        self._lock_fd: int | None = None
        self._mutex = threading.Lock()

    def add(self, sha: str) -> None:
        """Claim ``sha`` (no-op if this writer already has)."""
        with self._mutex:
            if sha in self.shas:
                return
            if self._lock_fd is None:
                self._lock_fd = os.open(self.lock.path, os.O_RDWR | os.O_CREAT, 0o644)
            fcntl.flock(self._lock_fd, fcntl.LOCK_SH)
            try:
                if self._file is None:  # created and locked under the store lock: no deleter sees it unlocked
                    path = self.claims_dir / f"{os.getpid()}-{uuid.uuid4().hex}"
                    f = open(path, "xb", buffering=0)  # noqa: SIM115 (held until release)
                    fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                    self.path, self._file = path, f
                self._file.write(f"{sha}\n".encode())
            finally:
                fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            self.shas.add(sha)

    def release(self) -> None:
        """Drop every claim (call after the rows referencing these blobs are committed, or after discarding)."""
        with self._mutex:
            if self.path is not None:
                self.path.unlink(missing_ok=True)
            self._close()
            self.shas.clear()

    def _close(self) -> None:
        if self._file is not None:
            self._file.close()
        if self._lock_fd is not None:
            os.close(self._lock_fd)
        self.path, self._file, self._lock_fd = None, None, None

    def __del__(self) -> None:  # a writer dropped without release: its claims lapse (its file becomes stale)
        with suppress(Exception):
            self._close()


def live_claims(claims_dir: Path, *, exclude: Claim | None = None) -> set[str]:
    """Every digest claimed by a live writer other than ``exclude``; stale claim files (their writer died or was
    dropped) are removed. Call only while holding the store lock exclusively."""
    skip = exclude.path if exclude is not None else None
    out: set[str] = set()
    for p in claims_dir.iterdir():
        if p == skip:
            continue
        try:
            f = open(p, "rb")  # noqa: SIM115
        except FileNotFoundError:  # released meanwhile: its rows are committed
            continue
        with f:
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:  # its writer is alive
                out.update(line for line in f.read().decode("ascii", "replace").split() if line)
                continue
            p.unlink(missing_ok=True)  # nobody holds it: stale
    return out
