"""Content-addressed blob store on the local filesystem.

A blob is named by the sha256 hex digest of its bytes and lives at ``<root>/<ab>/<cd>/<digest>``.
Writes go to a temporary file in ``<root>/.tmp`` first and are moved into place with an atomic
``os.replace``, so a reader never sees a partial blob and a crash leaves at most a temp file (swept
by :meth:`BlobStore.sweep_tmp`). Identical content is stored once; storing content that already exists
touches the blob (its mtime becomes the time of that write), so a blob's age is the time since it was
last written, the age guard of :func:`storage.gc.sweep_orphans`.

Writers in flight claim the digests they store or reuse (:mod:`storage.claims`, done by :class:`NewBlobs`) and
every deletion of a blob rows might want goes through :meth:`BlobStore.delete_unreferenced`, which re-checks
under the store lock that no live writer claimed it and no committed row references it.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import stat
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from storage.claims import Claim, StoreLock, live_claims

__all__ = ["BlobStore", "BlobNotFound", "ChecksumMismatch", "NewBlobs"]

log = logging.getLogger(__name__)
_SHA_RE = re.compile(r"^[0-9a-f]{64}$")
_CHUNK = 1 << 20

References = Callable[[set[str]], set[str]]  # digests -> those that committed rows reference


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
        self.claims_dir = self.root / ".claims"
        self.claims_dir.mkdir(exist_ok=True)
        self.lock = StoreLock(self.root / ".lock")
        # Which digests committed rows reference; set by storage.db.Database(blobs=...). Without it nothing is
        # deleted by delete_unreferenced (the orphan sweep, which asks the database itself, removes them later).
        self.references: References | None = None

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

    def _commit(self, tmp: Path, sha: str, claim: Claim | None = None) -> tuple[str, bool]:
        if claim is not None:  # before the existence check: a deleter either saw the claim or finished before
            claim.add(sha)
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

    def claim(self) -> Claim:
        """A new, empty set of claims for one writer (see :mod:`storage.claims`)."""
        return Claim(self.claims_dir, self.lock)

    def put_bytes(self, data: bytes, *, claim: Claim | None = None) -> tuple[str, bool]:
        """Store ``data``; returns ``(sha, created)`` (``created`` is False when it already existed). With
        ``claim`` the digest is claimed first (a writer whose rows will reference the blob must claim it)."""
        sha = hashlib.sha256(data).hexdigest()
        if claim is not None:
            claim.add(sha)
        if self._touch(sha):
            return sha, False
        return self._commit(self._write_tmp((data,)), sha)

    def put_stream(self, src: BinaryIO, *, claim: Claim | None = None) -> tuple[str, bool]:
        """Store everything read from ``src`` (streamed in 1 MiB chunks, hashed on the way)."""
        h = hashlib.sha256()

        def chunks() -> Iterator[bytes]:
            while chunk := src.read(_CHUNK):
                h.update(chunk)
                yield chunk

        tmp = self._write_tmp(chunks())
        return self._commit(tmp, h.hexdigest(), claim)

    def put_file(self, path: str | Path, *, claim: Claim | None = None) -> tuple[str, bool]:
        """Store a copy of the file at ``path``."""
        with open(path, "rb") as f:
            return self.put_stream(f, claim=claim)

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
    @contextmanager
    def deleting(self, *, exclude: Claim | None = None) -> Iterator[set[str]]:
        """Hold the store lock exclusively for a check-and-delete; yields the digests live writers (other than
        ``exclude``) claim. Ask the database only inside the block (after the claims were read), delete only
        blobs neither claimed nor referenced, and keep the block short: writers adding a claim wait for it."""
        with self.lock.exclusive():
            yield live_claims(self.claims_dir, exclude=exclude)

    def delete_unreferenced(
        self, shas: Iterable[str], *, exclude: Claim | None = None, references: References | None = None
    ) -> int:
        """Delete those of ``shas`` that no live writer claims (but ``exclude``) and no committed row references
        (``references``, default :attr:`references`), checked under the store lock; how many were removed.
        Without a way to ask the database nothing is deleted (the orphan sweep removes real orphans later)."""
        refs = references if references is not None else self.references
        cand = {s for s in shas if s}
        if not cand or refs is None:
            return 0
        with self.deleting(exclude=exclude) as claimed:
            cand -= claimed
            if cand:
                cand -= refs(cand)
            return sum(self.delete(s) for s in sorted(cand))

    def delete(self, sha: str) -> bool:
        """Remove blob ``sha``; returns whether it existed. Empty fan-out directories are removed. Unguarded:
        for blobs nothing can reference (use :meth:`delete_unreferenced` otherwise)."""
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
    """The blobs one write puts into ``store``: :meth:`put` claims and stores bytes and remembers the blobs it
    created (not those that already existed, which other rows may reference); :meth:`discard` deletes those of
    them that no other writer claims and no committed row references, so a write that fails leaves the store as
    it was without taking a blob from a concurrent write that reused it. The claims last until :meth:`release`
    (or :meth:`discard`): call it after the rows that reference these blobs are committed (:meth:`committing`).
    ``references`` (default ``store.references``) asks the database which digests rows reference. ``put`` may
    be called from several threads."""

    def __init__(self, store: BlobStore, *, references: References | None = None) -> None:
        self.store = store
        self.created: list[str] = []
        self.claim = store.claim()
        self._references = references
        self._mutex = threading.Lock()

    def put(self, data: bytes) -> str:
        """Store ``data``; its digest."""
        sha, created = self.store.put_bytes(data, claim=self.claim)
        if created:
            with self._mutex:
                self.created.append(sha)
        return sha

    def put_file(self, path: str | Path) -> str:
        """Store a copy of the file at ``path``; its digest."""
        sha, created = self.store.put_file(path, claim=self.claim)
        if created:
            with self._mutex:
                self.created.append(sha)
        return sha

    def release(self) -> None:
        """Drop this write's claims: its rows are committed (they now keep the blobs)."""
        self.claim.release()

    def discard(self) -> None:
        """Delete the blobs this write created that nobody else claims or references, then drop the claims. Best
        effort: when the database cannot be asked the blobs stay (orphans for the sweep) and the error is logged,
        so the write's own error is the one that propagates."""
        try:
            self.store.delete_unreferenced(self.created, exclude=self.claim, references=self._references)
        except Exception:
            log.exception("could not discard %d new blob(s); the orphan sweep will", len(self.created))
        finally:
            self.created.clear()
            self.claim.release()

    @contextmanager
    def discarded_on_error(self) -> Iterator[None]:
        """Run the block; when it raises, :meth:`discard` first, then the error goes on (claims are kept when it
        succeeds: the rows are still to be committed)."""
        try:
            yield
        except BaseException:
            self.discard()
            raise

    @contextmanager
    def committing(self) -> Iterator[None]:
        """Run the block that commits the rows referencing these blobs: when it raises, :meth:`discard`, else
        :meth:`release` once it has committed."""
        with self.discarded_on_error():
            yield
        self.release()
