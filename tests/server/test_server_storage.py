"""storage/: the content-addressed blob store, the SQLite configuration, migrations, garbage collection."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import pytest
from sqlalchemy import inspect, text
from sqlalchemy.exc import IntegrityError

from storage.blobs import BlobNotFound, BlobStore, ChecksumMismatch, NewBlobs
from storage.db import Database
from storage.gc import delete_unreferenced, referenced
from storage.models import Demo, Frame


def test_blobs_are_content_addressed_and_deduplicated(tmp_path: Path) -> None:
    store = BlobStore(tmp_path / "b")
    data = os.urandom(3000)
    sha, created = store.put_bytes(data)
    assert sha == hashlib.sha256(data).hexdigest() and created
    assert store.path(sha) == tmp_path / "b" / sha[:2] / sha[2:4] / sha
    assert store.put_bytes(data) == (sha, False)
    src = tmp_path / "src.bin"
    src.write_bytes(data)
    assert store.put_file(src) == (sha, False)
    assert store.read(sha) == data and list(store.iter_shas()) == [sha]
    assert list(store.tmp_dir.iterdir()) == []  # temp files were renamed into place
    store.verify(sha)
    store.path(sha).write_bytes(b"bit rot")
    with pytest.raises(ChecksumMismatch):
        store.verify(sha)
    assert store.delete(sha) and not store.delete(sha)
    assert not (tmp_path / "b" / sha[:2]).exists()  # empty fan-out directories are removed
    with pytest.raises(BlobNotFound):
        store.read(sha)


@pytest.mark.parametrize("bad", ["../../etc/passwd", "ABC", "g" * 64, "a" * 63, ""])
def test_blob_names_must_be_digests(tmp_path: Path, bad: str) -> None:
    with pytest.raises(ValueError, match="not a sha256 hex digest"):
        BlobStore(tmp_path).path(bad)


def test_failed_write_leaves_no_temp_file(tmp_path: Path) -> None:
    store = BlobStore(tmp_path)

    class Broken:
        def read(self, n: int) -> bytes:
            raise OSError("disk on fire")

    with pytest.raises(OSError, match="disk on fire"):
        store.put_stream(Broken())  # type: ignore[arg-type]
    assert list(store.tmp_dir.iterdir()) == [] and list(store.iter_shas()) == []


def test_sqlite_is_configured_and_migrated(tmp_path: Path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'x.db'}")
    db.migrate()
    db.migrate()  # idempotent
    with db.read() as s:
        assert s.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert s.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert s.execute(text("SELECT version_num FROM alembic_version")).scalar() == "0002"
    tables = set(inspect(db.engine).get_table_names())
    assert {"demos", "frames", "masks", "trajectories", "live_scenes", "warp_results", "runs", "jobs"} <= tables
    with pytest.raises(IntegrityError), db.write() as s:  # foreign keys are enforced
        s.add(Frame(demo_id=999, index=0, rgb_sha="a" * 64, depth_sha="b" * 64, thumb_sha="c" * 64))


def test_gc_deletes_only_unreferenced_blobs_after_commit(tmp_path: Path) -> None:
    store = BlobStore(tmp_path / "b")
    db = Database(f"sqlite:///{tmp_path / 'x.db'}", blobs=store)
    db.migrate()
    keep, drop = store.put_bytes(b"keep")[0], store.put_bytes(b"drop")[0]
    with db.write() as s:
        d = Demo(name="d", layout="npz", width=1, height=1, fx=1, fy=1, cx=0, cy=0, num_frames=1)
        s.add(d)
        s.flush()
        s.add(Frame(demo_id=d.id, index=0, rgb_sha=keep, depth_sha=keep, thumb_sha=keep))
    with db.read() as s:
        assert referenced(s, [keep, drop]) == {keep}
    assert delete_unreferenced(db, store, [keep, drop]) == 1
    assert set(store.iter_shas()) == {keep}


def test_new_blobs_discard_only_what_they_created(tmp_path: Path) -> None:
    store = BlobStore(tmp_path / "b", fsync=False)
    shared, _ = store.put_bytes(b"referenced by an earlier row")
    new = NewBlobs(store, references=lambda shas: set())  # no row references anything
    with pytest.raises(RuntimeError, match="write failed"), new.discarded_on_error():
        assert new.put(b"referenced by an earlier row") == shared  # existed: not this write's
        fresh = new.put(b"this write's blob")
        assert new.created == [fresh] and store.exists(fresh)
        raise RuntimeError("write failed")
    assert list(store.iter_shas()) == [shared] and new.created == []
    with new.discarded_on_error():  # a write that succeeds keeps its blobs
        kept = new.put(b"kept")
    assert set(store.iter_shas()) == {shared, kept}


def test_a_discard_that_cannot_ask_the_database_keeps_the_blobs_and_the_writes_error(tmp_path: Path) -> None:
    store = BlobStore(tmp_path / "b", fsync=False)

    def db_down(shas: set[str]) -> set[str]:
        raise ConnectionError("database unreachable")

    new = NewBlobs(store, references=db_down)
    with pytest.raises(RuntimeError, match="write failed"), new.discarded_on_error():
        sha = new.put(b"new blob")
        raise RuntimeError("write failed")
    assert store.exists(sha)  # an orphan for the sweep, never a blob deleted unchecked
    assert list(store.claims_dir.iterdir()) == []  # the claims are dropped all the same
    assert NewBlobs(store).store.delete_unreferenced([sha]) == 0  # without a database nothing is deleted
    assert store.exists(sha)
