"""Content-addressed blob store on the local filesystem.

A blob is named by the sha256 hex digest of its bytes and lives at ``<root>/<ab>/<cd>/<digest>``.
Writes go to a temporary file in ``<root>/.tmp`` first and are moved into place with an atomic
``os.replace``, so a reader never sees a partial blob and a crash leaves at most a temp file (swept
by :meth:`BlobStore.sweep_tmp`). Identical content is stored once; storing content that already exists
touches the blob (its mtime becomes the time of that write), so a blob's age is the time since it was
last written, the age guard of :func:`storage.gc.sweep_orphans`.
"""

from __future__ import annotations

import hashlib
import os
import re
import stat
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

__all__ = ["BlobStore", "BlobNotFound", "ChecksumMismatch", "NewBlobs"]

_SHA_RE = re.compile(r"^[0-9a-f]{64}$")
_CHUNK = 1 << 20


class BlobNotFound(KeyError):
    """No blob with that digest."""


class ChecksumMismatch(RuntimeError):
    """A stored blob's content does not hash to its name (disk corruption)."""


class BlobStore:
    """Content-addressed files under ``root``; digests are lowercase sha256 hex strings."""

    def __init__(self, root: str | Path, *, fsync: bool = True) -> None:
        self.root = Path(root)
        self.fsync = fsync
        self.tmp_dir = self.root / ".tmp"
        self.tmp_dir.mkdir(parents=True, exist_ok=True)

    # -- naming ---------------------------------------------------------------------------------
    def path(self, sha: str) -> Path:
        """Path of blob ``sha`` (whether or not it exists). Rejects anything but a sha256 hex digest."""
        if not isinstance(sha, str) or not _SHA_RE.match(sha):
            raise ValueError(f"not a sha256 hex digest: {sha!r}")
        return self.root / sha[:2] / sha[2:4] / sha

    def exists(self, sha: str) -> bool:
        return self.path(sha).is_file()

    # -- writing --------------------------------------------------------------------------------
    def _touch(self, sha: str) -> bool:
        """Whether blob ``sha`` exists; if so its mtime becomes now (it was just written again: an orphan sweep
        must treat it as fresh). One ``utime`` call: atomic against the sweep's rename."""
        p = self.path(sha)
        try:
            os.utime(p)
        except FileNotFoundError:
            return False
        except OSError:  # e.g. a read-only store: exists, not touched
            return p.is_file()
        return p.is_file()

    def _commit(self, tmp: Path, sha: str) -> tuple[str, bool]:
        if self._touch(sha):
            tmp.unlink(missing_ok=True)
            return sha, False
        dest = self.path(sha)
        for attempt in range(3):  # a concurrent delete may remove the emptied fan-out directory in between
            dest.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.replace(tmp, dest)
                break
            except FileNotFoundError:
                if attempt == 2 or not tmp.exists():
                    raise
        return sha, True

    def _write_tmp(self, chunks: Iterable[bytes]) -> Path:
        """Write ``chunks`` to a new temporary file (fsynced when the store is); removed if writing fails."""
        fd, name = tempfile.mkstemp(prefix="blob-", dir=self.tmp_dir)
        tmp = Path(name)
        try:
            with os.fdopen(fd, "wb") as f:
                for chunk in chunks:
                    f.write(chunk)
                f.flush()
                if self.fsync:
                    os.fsync(f.fileno())
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return tmp

    def put_bytes(self, data: bytes) -> tuple[str, bool]:
        """Store ``data``; returns ``(sha, created)`` (``created`` is False when it already existed)."""
        sha = hashlib.sha256(data).hexdigest()
        if self._touch(sha):
            return sha, False
        return self._commit(self._write_tmp((data,)), sha)

    def put_stream(self, src: BinaryIO) -> tuple[str, bool]:
        """Store everything read from ``src`` (streamed in 1 MiB chunks, hashed on the way)."""
        h = hashlib.sha256()

        def chunks() -> Iterator[bytes]:
            while chunk := src.read(_CHUNK):
                h.update(chunk)
                yield chunk

        tmp = self._write_tmp(chunks())
        return self._commit(tmp, h.hexdigest())

    def put_file(self, path: str | Path) -> tuple[str, bool]:
        """Store a copy of the file at ``path``."""
        with open(path, "rb") as f:
            return self.put_stream(f)

    # -- reading --------------------------------------------------------------------------------
    def read(self, sha: str) -> bytes:
        try:
            return self.path(sha).read_bytes()
        except FileNotFoundError:
            raise BlobNotFound(sha) from None

    def open(self, sha: str) -> BinaryIO:
        try:
            return open(self.path(sha), "rb")
        except FileNotFoundError:
            raise BlobNotFound(sha) from None

    def verify(self, sha: str) -> None:
        """Re-hash blob ``sha``; raises :class:`ChecksumMismatch` when the content changed on disk."""
        h = hashlib.sha256()
        with self.open(sha) as f:
            while chunk := f.read(_CHUNK):
                h.update(chunk)
        if h.hexdigest() != sha:
            raise ChecksumMismatch(f"blob {sha} hashes to {h.hexdigest()}")

    # -- deleting -------------------------------------------------------------------------------
    def delete(self, sha: str) -> bool:
        """Remove blob ``sha``; returns whether it existed. Empty fan-out directories are removed."""
        p = self.path(sha)
        try:
            p.unlink()
        except FileNotFoundError:
            return False
        self._prune(p)
        return True

    @staticmethod
    def _prune(p: Path) -> None:
        for d in (p.parent, p.parent.parent):
            try:
                d.rmdir()
            except OSError:
                break

    def delete_if_stale(self, sha: str, older_than_s: float) -> int | None:
        """Remove blob ``sha`` if it was last written more than ``older_than_s`` seconds ago: its size in bytes,
        or None when it is missing or fresh (kept).

        Safe against a concurrent write of the same content: the blob is first renamed into ``.tmp`` (atomic), then
        its age is read; a write that touched it before the rename makes it fresh and it is moved back, a write
        after the rename finds it missing and stores it anew."""
        p = self.path(sha)
        trash = self.tmp_dir / f"gc-{sha}-{os.getpid()}-{threading.get_ident()}"
        try:
            os.rename(p, trash)
        except FileNotFoundError:
            return None
        st = trash.stat()
        if time.time() - st.st_mtime <= older_than_s:
            for attempt in range(3):  # put back (identical bytes, should a writer have stored it meanwhile)
                p.parent.mkdir(parents=True, exist_ok=True)
                try:
                    os.replace(trash, p)
                    break
                except FileNotFoundError:
                    if attempt == 2:
                        raise
            return None
        trash.unlink()
        self._prune(p)
        return int(st.st_size)

    def iter_shas(self) -> Iterator[str]:
        """Every stored digest (for audits and tests)."""
        for p in self.root.glob("??/??/*"):
            if p.is_file() and _SHA_RE.match(p.name):
                yield p.name

    def iter_stats(self) -> Iterator[tuple[str, os.stat_result]]:
        """Every stored digest with its file's ``os.stat`` (size, mtime: when it was last written)."""
        for p in self.root.glob("??/??/*"):
            if not _SHA_RE.match(p.name):
                continue
            try:
                st = p.stat()
            except FileNotFoundError:  # deleted meanwhile
                continue
            if stat.S_ISREG(st.st_mode):
                yield p.name, st

    def iter_tmp(self) -> Iterator[tuple[Path, os.stat_result]]:
        """The files in ``.tmp`` (writes in progress, or left by crashed writers) with their ``os.stat``."""
        for p in self.tmp_dir.iterdir():
            try:
                st = p.stat()
            except FileNotFoundError:
                continue
            if stat.S_ISREG(st.st_mode):
                yield p, st

    def sweep_tmp(self, older_than_s: float = 3600.0) -> int:
        """Remove temp files left by crashed writers; returns how many were removed."""
        now = time.time()
        n = 0
        for p in self.tmp_dir.iterdir():
            try:
                if now - p.stat().st_mtime > older_than_s:
                    p.unlink()
                    n += 1
            except FileNotFoundError:
                continue
        return n


class NewBlobs:
    """The blobs one write puts into ``store``: :meth:`put` stores bytes and remembers the blobs it created
    (not those that already existed, which other rows may reference); :meth:`discard` deletes exactly those,
    so a write that fails leaves the store as it was. ``put`` may be called from several threads."""

    def __init__(self, store: BlobStore) -> None:
        self.store = store
        self.created: list[str] = []

    def put(self, data: bytes) -> str:
        """Store ``data``; its digest."""
        sha, created = self.store.put_bytes(data)
        if created:
            self.created.append(sha)
        return sha

    def put_file(self, path: str | Path) -> str:
        """Store a copy of the file at ``path``; its digest."""
        sha, created = self.store.put_file(path)
        if created:
            self.created.append(sha)
        return sha

    def discard(self) -> None:
        """Delete the blobs this write created."""
        for sha in self.created:
            self.store.delete(sha)
        self.created.clear()

    @contextmanager
    def discarded_on_error(self) -> Iterator[None]:
        """Run the block; when it raises, :meth:`discard` first, then the error goes on."""
        try:
            yield
        except BaseException:
            self.discard()
            raise
