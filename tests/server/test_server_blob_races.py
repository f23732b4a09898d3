"""Two writers sharing a content-addressed blob, in two processes: nothing a committed row references is deleted.

Race 1: import A creates a blob, import B (another process) reuses it, then A fails and discards its blobs.
Race 2: a demo is deleted (its blobs removed after the commit) while an import in another process reuses them.
The interleavings are forced with events between the processes (each step waits for the previous one)."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from pathlib import Path
from typing import Any

import pytest
from server_testlib import H, W, frames
from sqlalchemy import select

from ditto_core.camera import Intrinsics
from ditto_core.recording import MaskKind, Recording
from server.services import ingest
from server.services.demos import delete_demo
from server.settings import Settings
from storage.blobs import BlobStore, NewBlobs
from storage.db import Database
from storage.gc import sweep_orphans
from storage.models import Demo, Frame, Mask

_CTX = mp.get_context("spawn")  # a fresh interpreter, as a job worker process is
_STEP_S = 60.0


def _settings(data_dir: Path) -> Settings:
    return Settings(data_dir=data_dir, sample_demo=False, viewer=False, blob_fsync=False)


def _open(data_dir: Path) -> tuple[Settings, Database, BlobStore]:
    settings = _settings(data_dir)
    blobs = BlobStore(settings.blob_dir, fsync=False)
    db = Database(settings.resolved_database_url, blobs=blobs)  # wired as server/main.py and the workers do
    return settings, db, blobs


def _recording() -> Recording:
    rgb, depth, masks = frames()
    K = Intrinsics(fx=30.0, fy=31.0, cx=15.5, cy=11.5, width=W, height=H)
    return Recording.from_arrays(rgb, depth, K, masks={MaskKind.OBJECT: dict(enumerate(masks))})


def _stores(tmp_path: Path) -> tuple[Settings, Database, BlobStore]:
    data_dir = tmp_path / "data"
    data_dir.mkdir()
    settings, db, blobs = _open(data_dir)
    db.migrate()
    return settings, db, blobs


def _demo_blobs(db: Database, demo_id: int) -> set[str]:
    with db.read() as s:
        shas: set[str] = set()
        for f in s.scalars(select(Frame).where(Frame.demo_id == demo_id)):
            shas |= {f.rgb_sha, f.depth_sha, f.thumb_sha}
        shas |= set(s.scalars(select(Mask.sha).join(Frame, Mask.frame_id == Frame.id).where(Frame.demo_id == demo_id)))
    return shas


def _insert(enc: ingest.EncodedRecording, db: Database) -> int:
    with enc.inserting(db) as s:
        d = Demo(name="b", layout="npz", width=W, height=H, fx=1, fy=1, cx=0, cy=0, num_frames=len(enc.frames))
        s.add(d)
        s.flush()
        enc.add_rows(s, d.id)
        return int(d.id)


def _wait(ev: Any, what: str) -> None:
    if not ev.wait(_STEP_S):
        raise TimeoutError(f"the other process did not get to: {what}")


def _child(data_dir: str, role: str, ready: Any, go: Any, done: Any) -> None:
    """Encode the recording (storing or reusing its blobs), signal ``ready``, wait for ``go``, then either fail
    inside the insert (``role="fail"``: the import discards its blobs) or commit (``role="commit"``)."""
    settings, db, blobs = _open(Path(data_dir))
    enc = ingest.encode_recording(_recording(), blobs=blobs, settings=settings)
    (Path(data_dir) / f"{role}.created").write_text("\n".join(enc.blobs.created))
    ready.set()
    _wait(go, "go")
    if role == "fail":
        try:
            with enc.inserting(db):
                raise RuntimeError("import A fails after B reused its blobs")
        except RuntimeError:
            pass
    else:
        (Path(data_dir) / "commit.demo").write_text(str(_insert(enc, db)))
    db.dispose()
    done.set()


def _claim_and_die(data_dir: str, ready: Any) -> None:
    """Store a blob through a writer, then hang until killed (a worker process killed mid-import)."""
    _settings_, _db, blobs = _open(Path(data_dir))
    new = NewBlobs(blobs)
    (Path(data_dir) / "doomed.sha").write_text(new.put(b"stored by a writer that gets killed"))
    ready.set()
    time.sleep(_STEP_S)


def _start(tmp_path: Path, role: str) -> tuple[Any, Any, Any, Any]:
    ready, go, done = _CTX.Event(), _CTX.Event(), _CTX.Event()
    p = _CTX.Process(target=_child, args=(str(tmp_path / "data"), role, ready, go, done), daemon=True)
    p.start()
    return p, ready, go, done


def _finish(p: Any, done: Any) -> None:
    _wait(done, "done")
    p.join(_STEP_S)
    assert p.exitcode == 0


@pytest.mark.parametrize("b_commits_first", [False, True], ids=["a-fails-first", "b-commits-first"])
def test_a_failed_import_keeps_the_blobs_a_concurrent_import_reused(tmp_path: Path, b_commits_first: bool) -> None:
    settings, db, blobs = _stores(tmp_path)
    a, a_ready, a_go, a_done = _start(tmp_path, "fail")
    _wait(a_ready, "A stored its blobs")
    created_by_a = set((tmp_path / "data" / "fail.created").read_text().split())
    assert created_by_a and all(blobs.exists(sha) for sha in created_by_a)  # A created every blob
    enc = ingest.encode_recording(_recording(), blobs=blobs, settings=settings)  # B, this process: reuses all
    assert enc.blobs.created == []
    if b_commits_first:  # B's claims are dropped: the database must keep the blobs
        demo_id = _insert(enc, db)
        a_go.set()
        _finish(a, a_done)
    else:  # A discards while B is still in flight: B's claims must keep the blobs
        a_go.set()
        _finish(a, a_done)
        demo_id = _insert(enc, db)
    used = _demo_blobs(db, demo_id)
    assert used >= created_by_a
    missing = sorted(sha for sha in used if not blobs.exists(sha))
    assert missing == [], f"{len(missing)} of {len(used)} blobs of import B were deleted by import A's discard"
    for sha in used:
        blobs.verify(sha)
    db.dispose()


def test_deleting_a_demo_keeps_the_blobs_an_import_in_flight_reuses(tmp_path: Path) -> None:
    settings, db, blobs = _stores(tmp_path)
    old_id = ingest.import_recording(_recording(), db=db, blobs=blobs, settings=settings, name="old")
    shared = _demo_blobs(db, old_id)
    b, b_ready, b_go, b_done = _start(tmp_path, "commit")  # the import of the same content, another process
    _wait(b_ready, "B reused the blobs")
    assert (tmp_path / "data" / "commit.created").read_text() == ""  # B created nothing: it reuses them all
    with db.write() as s:  # the clean-up after this commit must not take B's blobs
        delete_demo(s, old_id)
    b_go.set()
    _finish(b, b_done)
    new_id = int((tmp_path / "data" / "commit.demo").read_text())
    assert _demo_blobs(db, new_id) == shared  # B's rows reference exactly the old demo's blobs
    missing = sorted(sha for sha in shared if not blobs.exists(sha))
    assert missing == [], f"{len(missing)} of {len(shared)} blobs reused by the import in flight were deleted"
    for sha in shared:
        blobs.verify(sha)
    assert blobs.delete_unreferenced(shared) == 0  # B's claims are gone now, its rows keep them
    db.dispose()


def test_a_killed_writers_claims_lapse_and_a_live_writers_claims_outlast_the_sweeps_age_guard(tmp_path: Path) -> None:
    _settings_, db, blobs = _stores(tmp_path)
    live = NewBlobs(blobs)
    sha = live.put(b"an import longer than the orphan sweep's age guard")
    past = time.time() - 7200
    os.utime(blobs.path(sha), (past, past))  # stored two hours ago, no row yet
    res = sweep_orphans(db, blobs, older_than_s=3600)
    assert res.removed == [] and blobs.exists(sha)  # claimed by a live writer: kept despite its age
    assert blobs.delete_unreferenced([sha]) == 0
    # a writer killed before its commit: its claim file stays, its lock goes with the process
    ready = _CTX.Event()
    p = _CTX.Process(target=_claim_and_die, args=(str(tmp_path / "data"), ready), daemon=True)
    p.start()
    _wait(ready, "the doomed writer claimed its blob")
    p.kill()
    p.join(_STEP_S)
    other = (tmp_path / "data" / "doomed.sha").read_text()
    stale = [f for f in blobs.claims_dir.iterdir() if f != live.claim.path]
    assert len(stale) == 1 and other in stale[0].read_text()
    assert blobs.delete_unreferenced([other]) == 1 and not stale[0].exists()  # stale claim lapsed and removed
    live.release()
    assert list(blobs.claims_dir.iterdir()) == []
    assert blobs.delete_unreferenced([sha]) == 1
    db.dispose()
