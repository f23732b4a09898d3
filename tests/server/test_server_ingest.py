"""A recording (server/services/ingest) or a job's masks (services/tasks.write_masks) are stored whole,
blobs and rows, or not at all."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from server_testlib import H, W, add_warp, frames
from sqlalchemy import func, select

from ditto_core.camera import Intrinsics
from ditto_core.errors import DittoError
from ditto_core.recording import MaskKind, Recording
from server.jobs.runner import context_for
from server.services import ingest
from server.services.tasks import write_masks
from server.settings import Settings
from storage.blobs import BlobStore
from storage.db import Database
from storage.models import Demo, Frame, LiveScene, Mask, MaskSource


def _stores(tmp_path: Path) -> tuple[Settings, Database, BlobStore]:
    settings = Settings(data_dir=tmp_path / "data", sample_demo=False, viewer=False, blob_fsync=False)
    settings.data_dir.mkdir(parents=True)
    blobs = BlobStore(settings.blob_dir, fsync=False)
    db = Database(settings.resolved_database_url, blobs=blobs)  # as the server wires them: discards ask the db
    db.migrate()
    return settings, db, blobs


def _recording() -> Recording:
    rgb, depth, masks = frames()
    K = Intrinsics(fx=30.0, fy=31.0, cx=15.5, cy=11.5, width=W, height=H)
    return Recording.from_arrays(rgb, depth, K, masks={MaskKind.OBJECT: dict(enumerate(masks))})


def _counts(db: Database) -> tuple[int, ...]:
    with db.read() as s:
        return tuple(int(s.scalar(select(func.count()).select_from(m)) or 0) for m in (Demo, Frame, Mask, LiveScene))


def test_imports_store_rows_blobs_and_intrinsics(tmp_path: Path) -> None:
    settings, db, blobs = _stores(tmp_path)
    rec = _recording()
    demo_id = ingest.import_recording(rec, db=db, blobs=blobs, settings=settings, name="d")
    live_id = ingest.store_live(rec, db=db, blobs=blobs, settings=settings, name="l")
    n = rec.num_frames
    assert _counts(db) == (1, n, n, 1)
    with db.read() as s:
        demo, live = s.get(Demo, demo_id), s.get(LiveScene, live_id)
        assert demo is not None and live is not None
        for row in (demo, live):
            assert (row.fx, row.fy, row.cx, row.cy, row.width, row.height) == (30.0, 31.0, 15.5, 11.5, W, H)
        used = {live.rgb_sha, live.depth_sha, live.thumb_sha}
        for f in s.scalars(select(Frame)):
            used |= {f.rgb_sha, f.depth_sha, f.thumb_sha}
        used |= set(s.scalars(select(Mask.sha)))
    assert set(blobs.iter_shas()) == used  # every blob is referenced, none is missing


@pytest.mark.parametrize("store", ["demo", "live"])
def test_a_failed_insert_leaves_no_rows_and_no_blobs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, store: str
) -> None:
    settings, db, blobs = _stores(tmp_path)

    def fail(*_: object) -> None:
        raise RuntimeError("insert failed on purpose")

    monkeypatch.setattr(ingest, "set_row_intrinsics", fail)  # raises inside the write transaction
    with pytest.raises(RuntimeError, match="on purpose"):
        if store == "demo":
            ingest.import_recording(_recording(), db=db, blobs=blobs, settings=settings, name="d")
        else:
            ingest.store_live(_recording(), db=db, blobs=blobs, settings=settings, name="l")
    assert _counts(db) == (0, 0, 0, 0)
    assert list(blobs.iter_shas()) == []


def test_masks_of_a_failed_write_leave_no_blobs(settings: Settings, demo: dict) -> None:
    ctx = context_for(settings)
    before = set(ctx.blobs.iter_shas())
    m = np.zeros((H, W), bool)
    m[3:9, 4:12] = True
    wrong = np.ones((H + 1, W), bool)  # the second mask does not fit the demo: nothing is written
    with pytest.raises(DittoError, match="shape"):
        write_masks(ctx, demo["id"], {"hand": {0: m, 1: wrong}}, source=MaskSource.AUTO, only_frames=None)
    assert set(ctx.blobs.iter_shas()) == before  # frame 0's new hand mask was removed again
    with ctx.db.read() as s:
        assert s.scalar(select(func.count()).select_from(Mask).where(Mask.kind == "hand")) == 0
    ctx.db.dispose()


class _NoProgress:
    def __call__(self, fraction: float, stage: str) -> None:
        pass

    def sub(self, lo: float, hi: float) -> _NoProgress:
        return self


def test_a_run_whose_row_cannot_be_written_leaves_no_video_blob(
    settings: Settings, demo: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The run's MP4 goes into the blob store before its row; when the row fails (here: on purpose; in use: the
    warp deleted meanwhile) the video is removed again, as for every other import."""
    import ditto_core.documents
    import ditto_core.sim
    import ditto_core.sim.run
    from server.services import tasks
    from storage.models import Run

    ctx = context_for(settings)
    with ctx.db.write() as s:
        warp_id = add_warp(s, demo["id"]).id
    before = set(ctx.blobs.iter_shas())

    def fake_run(warped: object, scene: object, *, out_dir: Path, **_: object) -> dict:
        (out_dir / "run.mp4").write_bytes(b"a video only this run made")
        return {"success": True, "video": "run.mp4"}

    def failing_row(**_: object) -> None:
        raise RuntimeError("insert failed on purpose")

    for module in (ditto_core.documents.WarpedDocument, ditto_core.documents.TrajDocument):
        monkeypatch.setattr(module, "model_validate", classmethod(lambda cls, d: d))
    monkeypatch.setattr(tasks, "demo_recording", lambda *a, **k: None)
    monkeypatch.setattr(ditto_core.sim.run, "demo_object_view", lambda *a: None)
    monkeypatch.setattr(ditto_core.sim, "render_live_scene", lambda *a, **k: object())
    monkeypatch.setattr(ditto_core.sim, "run_on_robot", fake_run)
    monkeypatch.setattr(tasks, "Run", failing_row)
    with pytest.raises(RuntimeError, match="on purpose"):
        tasks.run_task(ctx=ctx, job_id=1, params={"warp_id": warp_id}, progress=_NoProgress())  # type: ignore[arg-type]
    assert set(ctx.blobs.iter_shas()) == before
    assert list(settings.tmp_dir.iterdir()) == []
    with ctx.db.read() as s:
        assert s.scalar(select(func.count()).select_from(Run)) == 0
    ctx.db.dispose()
