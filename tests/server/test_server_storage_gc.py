"""The orphan sweep (storage.gc.sweep_orphans, ``ditto storage gc``): only blobs no row references and leftover
temp files, each only when older than the age guard; dry runs delete nothing; a concurrent import survives."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest
from server_testlib import H, W, frames
from sqlalchemy import select

from ditto_core.camera import Intrinsics
from ditto_core.cli import main as ditto
from ditto_core.recording import MaskKind, Recording
from server.services import ingest
from server.settings import Settings
from storage import gc
from storage.blobs import BlobStore
from storage.db import Database
from storage.gc import StoreUnavailable, open_store, sweep_orphans
from storage.models import Demo, Frame, Mask

HOUR = 3600.0


def _stores(tmp_path: Path) -> tuple[Settings, Database, BlobStore]:
    settings = Settings(data_dir=tmp_path / "data", sample_demo=False, viewer=False, blob_fsync=False)
    settings.data_dir.mkdir(parents=True)
    blobs = BlobStore(settings.blob_dir, fsync=False)
    db = Database(settings.resolved_database_url, blobs=blobs)
    db.migrate()
    return settings, db, blobs


def _age(path: Path, seconds: float) -> None:
    t = time.time() - seconds
    os.utime(path, (t, t))


def _referencing_frame(db: Database, sha: str) -> None:
    with db.write() as s:
        d = Demo(name="d", layout="npz", width=1, height=1, fx=1, fy=1, cx=0, cy=0, num_frames=1)
        s.add(d)
        s.flush()
        s.add(Frame(demo_id=d.id, index=0, rgb_sha=sha, depth_sha=sha, thumb_sha=sha))


def _recording() -> Recording:
    rgb, depth, masks = frames()
    K = Intrinsics(fx=30.0, fy=31.0, cx=15.5, cy=11.5, width=W, height=H)
    return Recording.from_arrays(rgb, depth, K, masks={MaskKind.OBJECT: dict(enumerate(masks))})


def _referenced_shas(db: Database) -> set[str]:
    with db.read() as s:
        used = set(s.scalars(select(Mask.sha)))
        for f in s.scalars(select(Frame)):
            used |= {f.rgb_sha, f.depth_sha, f.thumb_sha}
    return used


def _store_case(tmp_path: Path) -> tuple[Settings, Database, BlobStore, dict[str, object]]:
    """An old referenced blob, an old orphan, a fresh orphan, an old and a fresh temp file."""
    settings, db, blobs = _stores(tmp_path)
    kept, _ = blobs.put_bytes(b"referenced by a frame")
    _referencing_frame(db, kept)
    orphan, _ = blobs.put_bytes(b"left by a killed import" * 10)
    fresh, _ = blobs.put_bytes(b"an import in progress")
    old_tmp, new_tmp = blobs.tmp_dir / "blob-dead", blobs.tmp_dir / "blob-writing"
    old_tmp.write_bytes(b"x" * 7)
    new_tmp.write_bytes(b"y" * 5)
    for p in (blobs.path(kept), blobs.path(orphan), old_tmp):
        _age(p, 2 * HOUR)
    return settings, db, blobs, {"kept": kept, "orphan": orphan, "fresh": fresh, "old_tmp": old_tmp, "new_tmp": new_tmp}


def test_an_old_orphan_is_removed_a_referenced_blob_and_a_fresh_orphan_are_kept(tmp_path: Path) -> None:
    _, db, blobs, c = _store_case(tmp_path)
    res = sweep_orphans(db, blobs, older_than_s=HOUR)
    assert {(r.kind, r.path) for r in res.removed} == {("blob", blobs.path(c["orphan"])), ("temp", c["old_tmp"])}  # type: ignore[arg-type]
    assert res.bytes_freed == len(b"left by a killed import" * 10) + 7
    assert (res.scanned, res.referenced, res.fresh) == (3, 1, 2)
    assert set(blobs.iter_shas()) == {c["kept"], c["fresh"]}
    assert [p.name for p, _ in blobs.iter_tmp()] == ["blob-writing"]
    assert not blobs.path(c["orphan"]).parent.exists()  # its emptied fan-out directory went with it  # type: ignore[arg-type]
    blobs.verify(c["kept"])  # type: ignore[arg-type]
    # a shorter guard reaches the fresh orphan too, never the referenced blob
    res = sweep_orphans(db, blobs, older_than_s=0)
    assert {r.path for r in res.removed} == {blobs.path(c["fresh"]), c["new_tmp"]}  # type: ignore[arg-type]
    assert set(blobs.iter_shas()) == {c["kept"]}
    with pytest.raises(ValueError, match="older_than_s"):
        sweep_orphans(db, blobs, older_than_s=-1)


def test_a_dry_run_deletes_nothing(tmp_path: Path) -> None:
    _, db, blobs, c = _store_case(tmp_path)
    before = sorted(p.relative_to(blobs.root) for p in blobs.root.rglob("*"))
    dry = sweep_orphans(db, blobs, older_than_s=HOUR, dry_run=True)
    assert sorted(p.relative_to(blobs.root) for p in blobs.root.rglob("*")) == before
    real = sweep_orphans(db, blobs, older_than_s=HOUR)
    assert dry.dry_run and not real.dry_run
    assert [(r.path, r.size, r.kind) for r in dry.removed] == [(r.path, r.size, r.kind) for r in real.removed]
    assert dry.bytes_freed == real.bytes_freed > 0


def test_storing_existing_content_makes_an_old_blob_fresh(tmp_path: Path) -> None:
    """An import that stores content already there (an orphan of an earlier, killed import) touches it, so the
    sweep keeps it until the import's rows reference it."""
    _, db, blobs = _stores(tmp_path)
    sha, _ = blobs.put_bytes(b"the same frame")
    _age(blobs.path(sha), 2 * HOUR)
    assert blobs.put_bytes(b"the same frame") == (sha, False)
    assert time.time() - blobs.path(sha).stat().st_mtime < 60
    assert sweep_orphans(db, blobs, older_than_s=HOUR).removed == []
    _age(blobs.path(sha), 2 * HOUR)
    src = tmp_path / "f.bin"
    src.write_bytes(b"the same frame")
    assert blobs.put_file(src) == (sha, False)  # the streamed path as well
    assert sweep_orphans(db, blobs, older_than_s=HOUR).removed == [] and blobs.exists(sha)


def test_a_write_racing_with_the_removal_keeps_its_blob(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The orphan was old when the sweep listed it and unreferenced when it asked the database; an import then
    stores the same content (touching it) before the sweep removes it: the blob stays, and the import's row
    finds it."""
    _, db, blobs = _stores(tmp_path)
    sha, _ = blobs.put_bytes(b"deduplicated frame")
    _age(blobs.path(sha), 2 * HOUR)
    real = gc.referenced

    def then_an_import_writes(session, shas):  # type: ignore[no-untyped-def]
        found = real(session, shas)
        assert blobs.put_bytes(b"deduplicated frame") == (sha, False)
        return found

    monkeypatch.setattr(gc, "referenced", then_an_import_writes)
    res = sweep_orphans(db, blobs, older_than_s=HOUR)
    assert res.removed == [] and res.fresh == 1
    _referencing_frame(db, sha)
    assert blobs.read(sha) == b"deduplicated frame"
    assert [p.name for p, _ in blobs.iter_tmp()] == []  # put back, nothing left in .tmp
    # after the rename, a write finds the blob missing and stores it anew
    _age(blobs.path(sha), 2 * HOUR)
    trash = blobs.tmp_dir / "gc-moved"
    os.rename(blobs.path(sha), trash)
    assert blobs.put_bytes(b"deduplicated frame") == (sha, True)
    trash.unlink()


def test_a_concurrent_import_is_not_broken(tmp_path: Path) -> None:
    """A killed import left every blob of a recording (aged past the guard, no rows); the same recording is
    imported again (deduplicating against those orphans) while sweeps run back to back: every blob its rows
    reference exists and is intact, and nothing is left behind afterwards."""
    settings, db, blobs = _stores(tmp_path)
    rec = _recording()
    ingest.encode_recording(rec, blobs=blobs, settings=settings)  # the killed import: blobs, no rows
    orphans = set(blobs.iter_shas())
    assert orphans
    for sha in orphans:
        _age(blobs.path(sha), 2 * HOUR)
    done = threading.Event()
    errors: list[BaseException] = []

    def imports() -> None:
        try:
            for k in range(3):
                ingest.import_recording(rec, db=db, blobs=blobs, settings=settings, name=f"again {k}")
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)
        finally:
            done.set()

    t = threading.Thread(target=imports)
    t.start()
    sweeps = 0
    while not done.is_set() or sweeps == 0:
        sweep_orphans(db, blobs, older_than_s=HOUR)
        sweeps += 1
    t.join()
    assert not errors, errors
    used = _referenced_shas(db)
    assert used == orphans  # the same content: the import reused every orphan
    for sha in used:
        blobs.verify(sha)
    assert sweep_orphans(db, blobs, older_than_s=HOUR).removed == []
    assert set(blobs.iter_shas()) == used


def test_a_bad_store_or_database_is_refused(tmp_path: Path) -> None:
    settings, db, blobs = _stores(tmp_path)
    url = settings.resolved_database_url
    with pytest.raises(StoreUnavailable, match="no blob store"):
        open_store(tmp_path / "nowhere", url)
    with pytest.raises(StoreUnavailable, match="no SQLite database"):
        open_store(blobs.root, f"sqlite:///{tmp_path / 'missing.db'}")
    assert not (tmp_path / "missing.db").exists()  # not created as an empty database
    with pytest.raises(StoreUnavailable, match="not a database URL"):
        open_store(blobs.root, "no url at all")
    other = tmp_path / "other.db"
    Database(f"sqlite:///{other}").engine.connect().close()  # an empty, non-DITTO database
    with pytest.raises(StoreUnavailable, match="not a DITTO Studio database"):
        open_store(blobs.root, f"sqlite:///{other}")
    with pytest.raises(StoreUnavailable, match="cannot"):
        open_store(blobs.root, "postgresql+psycopg://u:secret@127.0.0.1:1/none")
    ok_db, ok_blobs = open_store(blobs.root, url)
    assert ok_blobs.root == blobs.root
    ok_db.dispose()


def test_the_command_lists_removes_and_fails_clearly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    settings, _, blobs, c = _store_case(tmp_path)
    data = str(settings.data_dir)
    assert ditto(["storage", "gc", "--data-dir", data, "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert f"would remove blob {blobs.path(c['orphan'])}" in out and "would remove temp" in out  # type: ignore[arg-type]
    assert "would remove 1 orphaned blob(s) and 1 temp file(s)" in out and blobs.exists(c["orphan"])  # type: ignore[arg-type]
    assert ditto(["storage", "gc", "--data-dir", data, "--older-than", "3h"]) == 0
    assert "removed 0 orphaned blob(s) and 0 temp file(s)" in capsys.readouterr().out
    assert ditto(["storage", "gc", "--data-dir", data]) == 0
    out = capsys.readouterr().out
    assert f"removed blob {blobs.path(c['orphan'])} (230 bytes)" in out  # type: ignore[arg-type]
    assert "freed 237 B (237 bytes)" in out and not blobs.exists(c["orphan"])  # type: ignore[arg-type]
    assert blobs.exists(c["kept"]) and blobs.exists(c["fresh"])  # type: ignore[arg-type]
    assert ditto(["storage", "gc", "--data-dir", str(tmp_path / "none")]) == 2
    assert "error: no data directory at" in capsys.readouterr().err
    assert ditto(["storage", "gc", "--data-dir", data, "--database-url", "sqlite:////nonexistent/x.db"]) == 2
    assert "error: no SQLite database at /nonexistent/x.db" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        ditto(["storage", "gc", "--data-dir", data, "--older-than", "soon"])
    assert "not an age" in capsys.readouterr().err
