"""The job functions: each takes ``(ctx, job_id, params, progress)``, calls the core and stores the
result, returning ``(result_type, result_id)``. The CLI calls the same core functions.

Core modules are imported lazily inside each task: a missing one fails that job with a clear reason
instead of breaking the server.
"""

from __future__ import annotations

import dataclasses
import importlib
import logging
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select

from ditto_core.errors import DittoError, InvalidConfig
from ditto_core.recording import MaskKind, Recording
from server.jobs.runner import Progress, WorkerContext
from server.services import media
from server.services.ingest import import_recording, store_live
from server.services.recordings import bad_frames, demo_recording, live_recording
from server.services.results import not_simulated
from storage.blobs import NewBlobs
from storage.gc import schedule_gc
from storage.models import Demo, Frame, LiveScene, LiveSource, Mask, MaskSource, Run, Trajectory, WarpResult, utcnow

__all__ = ["TASKS", "require", "make_config", "SAMPLE_TASK"]

Task = Callable[..., "tuple[str, int] | None"]
log = logging.getLogger(__name__)
SAMPLE_TASK = "coke_tray"


def require(module: str, name: str, *, job: str) -> Any:
    """``module.name``, or a DittoError saying that this installation cannot run ``job`` jobs."""
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError as exc:
        raise DittoError(
            f"{module}.{name} is not available ({exc}); {job} jobs cannot run in this installation"
        ) from None
    except AttributeError:
        raise DittoError(f"{module}.{name} is not available; {job} jobs cannot run in this installation") from None


def make_config(cls: type, options: dict[str, Any], *, label: str) -> Any:
    """Build a frozen config dataclass from JSON options; nested dataclass fields take dicts."""
    if not options:
        return cls()
    if not dataclasses.is_dataclass(cls):
        try:
            return cls(**options)
        except TypeError as exc:
            raise InvalidConfig(f"{label}: {exc}") from None
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise InvalidConfig(f"unknown {label} option(s) {unknown}: valid options are {sorted(names)}")
    base = cls()
    kwargs: dict[str, Any] = {}
    for key, value in options.items():
        default = getattr(base, key)
        if isinstance(value, dict) and dataclasses.is_dataclass(default) and not isinstance(default, type):
            kwargs[key] = make_config(type(default), value, label=f"{label}.{key}")
        elif isinstance(value, list) and isinstance(default, tuple):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    try:
        return dataclasses.replace(base, **kwargs)
    except (TypeError, ValueError) as exc:
        raise InvalidConfig(f"{label}: {exc}") from None


def _with_method(cls: type, options: dict[str, Any], method: str | None, *, label: str) -> Any:
    """Put the correspondence ``method`` into whichever field the config class names it."""
    opts = dict(options)
    if method and dataclasses.is_dataclass(cls):
        names = {f.name for f in dataclasses.fields(cls)}
        for field in ("method", "correspondence", "matcher"):
            if field in names:
                opts.setdefault(field, method)
                break
    return make_config(cls, opts, label=label)


# -- tasks -----------------------------------------------------------------------------------------
def sleep_task(*, ctx: WorkerContext, job_id: int, params: dict[str, Any], progress: Progress) -> None:
    """Internal: sleep ``seconds`` in small steps (cancellable), fail with ``fail`` if given."""
    seconds = float(params.get("seconds", 1.0))
    steps = max(1, int(seconds / 0.1))
    for k in range(steps):
        time.sleep(seconds / steps)
        if params.get("ignore_cancel"):
            continue
        progress((k + 1) / steps, "sleeping")
    if params.get("fail"):
        raise DittoError(str(params["fail"]))
    return None


def sample_demo_task(*, ctx: WorkerContext, job_id: int, params: dict[str, Any], progress: Progress) -> tuple[str, int]:
    """Render the sample demonstration with the benchmark generator and import it like an upload."""
    make_episode = require("ditto_core.bench.make", "make_episode", job="sample-demo")
    from ditto_core.io import load_recording

    task = str(params.get("task", SAMPLE_TASK))
    work = ctx.settings.tmp_dir / f"sample-{job_id}"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    try:
        progress(0.0, f"rendering the sample demonstration ({task})")
        resolution = tuple(int(v) for v in params.get("resolution", (320, 240)))
        path = make_episode(
            work,
            task,
            seed=int(params.get("seed", 0)),
            resolution=resolution,
            progress=progress.sub(0.0, 0.6),
            # The renderer's masks come along as "imported" masks, so Extract works on the first click;
            # the user can still re-run segmentation or edit them.
            write_masks=True,
        )
        rec = load_recording(path)
        demo_id = import_recording(
            rec,
            db=ctx.db,
            blobs=ctx.blobs,
            settings=ctx.settings,
            name=f"sample: {task}",
            task=task,
            is_sample=True,
            progress=progress.sub(0.6, 1.0),
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return "demo", demo_id


def _prompts(params: dict[str, Any]) -> list[Any]:
    Prompt = require("ditto_core.segment", "Prompt", job="segment")
    out = []
    for p in params.get("points", []):
        out.append(
            Prompt(
                kind=MaskKind(p["kind"]),
                point=(float(p["x"]), float(p["y"])),
                positive=bool(p.get("positive", True)),
                frame=int(p["frame"]),
            )
        )
    for b in params.get("boxes", []):
        out.append(Prompt(kind=MaskKind(b["kind"]), box=tuple(float(v) for v in b["box"]), frame=int(b["frame"])))
    return out


def segment_task(*, ctx: WorkerContext, job_id: int, params: dict[str, Any], progress: Progress) -> tuple[str, int]:
    segment_recording = require("ditto_core.segment", "segment_recording", job="segment")
    SegmentConfig = require("ditto_core.segment", "SegmentConfig", job="segment")
    demo_id = int(params["demo_id"])
    config = make_config(SegmentConfig, dict(params.get("options") or {}), label="segment")
    prompts = _prompts(params)
    with ctx.db.read() as s:
        rec = demo_recording(s, demo_id, blobs=ctx.blobs)
    progress(0.0, "segmenting")
    result = segment_recording(rec, config, prompts=prompts, progress=progress.sub(0.0, 0.9))
    only = set(int(i) for i in params["frames"]) if params.get("frames") is not None else None
    source = MaskSource.PROMPT if prompts else MaskSource.AUTO
    write_masks(ctx, demo_id, result.masks, source=source, only_frames=only)
    ts = result.time_steps
    with ctx.db.write() as s:
        demo = s.get(Demo, demo_id)
        if demo is not None and only is None:
            if ts.t_start is not None:
                demo.t_start = int(ts.t_start)
            if ts.t_stop is not None:
                demo.t_stop = int(ts.t_stop)
    return "masks", demo_id


def write_masks(
    ctx: WorkerContext,
    demo_id: int,
    masks: dict[Any, dict[int, np.ndarray]],
    *,
    source: MaskSource,
    only_frames: set[int] | None,
) -> int:
    """Store masks; without ``only_frames`` imported/edited masks are kept (automatic results never
    overwrite a user's work), with it every mask of those frames is replaced: a kind the new result has
    no mask for on such a frame is deleted."""
    encoded: list[tuple[str, int, str]] = []
    new = NewBlobs(ctx.blobs)
    with ctx.db.read() as s:
        demo = s.get(Demo, demo_id)
        if demo is None:
            raise DittoError(f"demo {demo_id} was deleted while segmenting")
        shape = (demo.height, demo.width)
    with new.committing():
        for kind, frames in masks.items():
            k = MaskKind(kind)
            for i, m in frames.items():
                if only_frames is not None and int(i) not in only_frames:
                    continue
                arr = np.asarray(m, dtype=bool)
                if arr.shape != shape:
                    raise DittoError(
                        f"segmentation returned a {k.value} mask of shape {arr.shape} for frame {i}, expected {shape}"
                    )
                encoded.append((k.value, int(i), new.put(media.encode_mask(arr))))
        with ctx.db.write() as s:
            frame_ids = dict(s.execute(select(Frame.index, Frame.id).where(Frame.demo_id == demo_id)).all())
            existing = {
                (m.frame_id, m.kind): m
                for m in s.scalars(select(Mask).join(Frame, Mask.frame_id == Frame.id).where(Frame.demo_id == demo_id))
            }
            old: list[str] = []
            keep = {MaskSource.IMPORTED.value, MaskSource.EDITED.value}
            n = 0
            for kind, i, sha in encoded:
                fid = frame_ids.get(i)
                if fid is None:
                    continue
                row = existing.get((fid, kind))
                if row is None:
                    s.add(Mask(frame_id=fid, kind=kind, source=source.value, sha=sha))
                elif only_frames is not None or row.source not in keep:
                    old.append(row.sha)
                    row.sha, row.source, row.updated_at = sha, source.value, utcnow()
                else:
                    continue
                n += 1
            if only_frames is not None:
                written = {(frame_ids.get(i), kind) for kind, i, _ in encoded}
                wanted = {frame_ids[i] for i in only_frames if i in frame_ids}
                for (fid, kind), row in existing.items():
                    if fid in wanted and (fid, kind) not in written:
                        old.append(row.sha)
                        s.delete(row)
            schedule_gc(s, old)
    return n


def extract_task(*, ctx: WorkerContext, job_id: int, params: dict[str, Any], progress: Progress) -> tuple[str, int]:
    extract_trajectory = require("ditto_core.trajectory", "extract_trajectory", job="extract")
    ExtractConfig = require("ditto_core.trajectory", "ExtractConfig", job="extract")
    demo_id = int(params["demo_id"])
    method = params.get("method")
    options = dict(params.get("options") or {})
    config = _with_method(ExtractConfig, options, method, label="extract")
    t0 = time.perf_counter()
    with ctx.db.read() as s:
        rec = demo_recording(s, demo_id, blobs=ctx.blobs)
        bad = bad_frames(s, demo_id)
    t1 = time.perf_counter()
    doc = extract_trajectory(rec, config, bad_frames=bad, progress=progress)
    log.info(
        "extract job %s: recording %.2f s, extract_trajectory %.2f s (progress: %d writes, %.2f s)",
        job_id,
        t1 - t0,
        time.perf_counter() - t1,
        progress.writes,
        progress.write_s,
    )
    data = doc.model_dump(mode="json")
    data["episode"] = f"demo:{demo_id}"
    steps = data.get("steps") or []
    metrics = {
        "frames": len(data.get("frames", [])),
        "mean_inliers": float(np.mean(data["inliers"])) if data.get("inliers") else None,
        "mean_rmse": float(np.mean(data["rmse"])) if data.get("rmse") else None,
        "weak_steps": sum(1 for st in steps if st.get("weak")),
        "warnings": len(data.get("warnings", [])),
    }
    with ctx.db.write() as s:
        traj = Trajectory(
            demo_id=demo_id,
            method=str(data.get("method") or method or "default"),
            config={"method": method, **options},
            document=data,
            metrics=metrics,
        )
        s.add(traj)
        s.flush()
        return "trajectory", traj.id


def warp_task(*, ctx: WorkerContext, job_id: int, params: dict[str, Any], progress: Progress) -> tuple[str, int]:
    warp_trajectory = require("ditto_core.warp", "warp_trajectory", job="warp")
    WarpConfig = require("ditto_core.warp", "WarpConfig", job="warp")
    from ditto_core.documents import TrajDocument

    traj_id, live_id = int(params["trajectory_id"]), int(params["live_id"])
    method = params.get("method")
    options = dict(params.get("options") or {})
    config = _with_method(WarpConfig, options, method, label="warp")
    with ctx.db.read() as s:
        traj_row = s.get(Trajectory, traj_id)
        if traj_row is None:
            raise DittoError(f"trajectory {traj_id} was deleted")
        traj = TrajDocument.model_validate(traj_row.document)
        demo = demo_recording(s, traj_row.demo_id, blobs=ctx.blobs)
        live = live_recording(s, live_id, blobs=ctx.blobs)
    doc = warp_trajectory(traj, demo, live, config, live_frame=int(params.get("live_frame", 0)), progress=progress)
    data = doc.model_dump(mode="json")
    data["live"] = f"live:{live_id}"
    with ctx.db.write() as s:
        row = WarpResult(
            trajectory_id=traj_id,
            live_id=live_id,
            method=str(data.get("method") or method or "default"),
            config={"method": method, **options},
            document=data,
        )
        s.add(row)
        s.flush()
        return "warp", row.id


def _scene_recording(scene: Any) -> Recording:
    if isinstance(scene, Recording):
        return scene
    for attr in ("recording", "observation", "live"):
        rec = getattr(scene, attr, None)
        if isinstance(rec, Recording):
            return rec
    raise DittoError(f"render_live_scene returned {type(scene).__name__} without a Recording")


def live_scene_task(*, ctx: WorkerContext, job_id: int, params: dict[str, Any], progress: Progress) -> tuple[str, int]:
    render_live_scene = require("ditto_core.sim", "render_live_scene", job="live-scene")
    task, seed = str(params["task"]), int(params.get("seed", 0))
    resolution = (int(params.get("width", 640)), int(params.get("height", 480)))
    progress(0.0, f"rendering a simulated {task} scene (seed {seed})")
    scene = render_live_scene(task, seed, resolution=resolution)
    rec = _scene_recording(scene)
    state = {"task": task, "seed": seed, "resolution": list(resolution)}
    live_id = store_live(
        rec,
        db=ctx.db,
        blobs=ctx.blobs,
        settings=ctx.settings,
        name=f"sim: {task} #{seed}",
        source=LiveSource.SIMULATED,
        task=task,
        seed=seed,
        state=state,
    )
    return "live", live_id


def run_task(*, ctx: WorkerContext, job_id: int, params: dict[str, Any], progress: Progress) -> tuple[str, int]:
    from ditto_core.documents import WarpedDocument

    warp_id = int(params["warp_id"])
    with ctx.db.read() as s:
        warp = s.get(WarpResult, warp_id)
        if warp is None:
            raise DittoError(f"warp result {warp_id} was deleted")
        live = s.get(LiveScene, warp.live_id)
        if live is None or live.source != LiveSource.SIMULATED.value or not live.task:
            raise DittoError(not_simulated(warp_id))  # start_run refuses it; a job queued directly lands here
        warped = WarpedDocument.model_validate(warp.document)
        state = dict(live.state or {})
        # The demonstration's start frame and object mask tell the live object from what touches it
        # (a drawer from its carcass), as in `ditto sim run`; a run still goes without it if the demo is gone.
        traj_row = s.get(Trajectory, warp.trajectory_id)
        demo_rec = traj = None
        if traj_row is not None:
            from ditto_core.documents import TrajDocument

            traj = TrajDocument.model_validate(traj_row.document)
            demo_rec = demo_recording(s, traj_row.demo_id, blobs=ctx.blobs)
    render_live_scene = require("ditto_core.sim", "render_live_scene", job="run")
    run_on_robot = require("ditto_core.sim", "run_on_robot", job="run")
    demo_view = None
    if demo_rec is not None and traj is not None:
        demo_view = require("ditto_core.sim.run", "demo_object_view", job="run")(demo_rec, traj)
    res = state.get("resolution") or [live.width, live.height]
    progress(0.0, "building the simulated scene")
    scene = render_live_scene(
        str(state.get("task", live.task)), int(state.get("seed", live.seed or 0)), resolution=(int(res[0]), int(res[1]))
    )
    out_dir = ctx.settings.tmp_dir / f"run-{job_id}"
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.mkdir(parents=True)
    video_sha: str | None = None
    new = NewBlobs(ctx.blobs)  # the video is removed again if its row cannot be written
    try:
        doc = run_on_robot(warped, scene, out_dir=out_dir, progress=progress.sub(0.05, 0.95), demo=demo_view)
        data = doc.model_dump(mode="json") if hasattr(doc, "model_dump") else dict(doc)
        video = data.get("video") or data.get("video_path")
        if video:
            vp = Path(str(video))
            vp = vp if vp.is_absolute() else out_dir / vp
            if vp.is_file():
                video_sha = new.put_file(vp)
        with new.committing(), ctx.db.write() as s:
            run = Run(
                warp_id=warp_id,
                success=bool(data.get("success", False)),
                phases=dict(data.get("phases") or {}),
                metrics=dict(data.get("metrics") or {}),
                document=data,
                video_sha=video_sha,
            )
            s.add(run)
            s.flush()
            return "run", run.id
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)


TASKS: dict[str, Task] = {
    "sleep": sleep_task,
    "sample_demo": sample_demo_task,
    "segment": segment_task,
    "extract": extract_task,
    "warp": warp_task,
    "live_scene": live_scene_task,
    "run": run_task,
}
