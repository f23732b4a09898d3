"""The demonstration a simulated run imitates when the user gives none: the benchmark's demo of the task.

``prepare_demo(task, work_dir)`` renders demo 0 of the task with :func:`ditto_core.bench.make.make_episode`,
segments it with the segmentation pipeline (:func:`ditto_core.segment.segment_recording`: hands +
tabletop clusters, the default a user gets, not the renderer's ground-truth masks), writes the masks
into the episode and extracts the TRAJ with :func:`ditto_core.trajectory.extract_trajectory`. The
episode and its TRAJ are cached in ``work_dir`` so a benchmark renders each task's demo once.

Extraction uses the core's defaults; should they fail (the rendered demos move fast, about 25 frames
from grasp to release), a second try samples every frame of that interval (at most 31) on the
unmasked images.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from ditto_core.documents import TrajDocument
from ditto_core.errors import TrackingFailed
from ditto_core.recording import MaskKind, Recording

__all__ = ["DemoBundle", "prepare_demo", "sim_extract_config", "LIVE_SEED_OFFSET", "live_scene_seed"]

Progress = Callable[[float, str], None]
MaskSource = Literal["segment", "gt"]
# Live scenes are drawn from seeds far from the benchmark's demo seeds (seed * 1000 + k), so the live
# scene is never the demonstration's own scene.
LIVE_SEED_OFFSET = 500_000


def live_scene_seed(seed: int) -> int:
    """The :func:`~ditto_core.scenes.sample_scene` seed of live scene ``seed``."""
    return LIVE_SEED_OFFSET + int(seed)


@dataclass(frozen=True)
class DemoBundle:
    traj: TrajDocument
    recording: Recording
    episode_dir: Path


def sim_extract_config(recording: Recording) -> object:
    """The :class:`~ditto_core.trajectory.ExtractConfig` used for rendered demos (every frame, unmasked)."""
    from ditto_core.trajectory import ExtractConfig

    ts = recording.time_steps
    n = 11
    if ts.t_start is not None and ts.t_stop is not None:
        n = max(11, min(31, ts.t_stop - ts.t_start + 1))
    return ExtractConfig(frames=n, mask_images=False)


def _extract(rec: Recording, progress: Progress | None) -> TrajDocument:
    from ditto_core.trajectory import ExtractConfig, extract_trajectory

    try:
        return extract_trajectory(rec, ExtractConfig(), progress=progress)
    except TrackingFailed:
        # a second try sampling every frame of the grasp interval on unmasked images
        return extract_trajectory(rec, sim_extract_config(rec), progress=progress)  # type: ignore[arg-type]


def prepare_demo(
    task: str,
    work_dir: str | Path,
    *,
    resolution: tuple[int, int] = (640, 480),
    masks: MaskSource = "segment",
    progress: Progress | None = None,
) -> DemoBundle:
    """Render (or reuse), segment and extract the benchmark demonstration 0 of ``task`` in ``work_dir``."""
    from ditto_core.bench.make import make_episode
    from ditto_core.io import load_recording
    from ditto_core.io.masks import write_masks

    ep = Path(work_dir) / f"{task}_{resolution[0]}x{resolution[1]}_{masks}"
    traj_path = ep / "traj.json"
    if traj_path.is_file():
        return DemoBundle(TrajDocument.model_validate_json(traj_path.read_text()), load_recording(ep), ep)
    report = progress or (lambda f, s: None)
    report(0.0, f"rendering the {task} demonstration")
    make_episode(ep, task, resolution=resolution, write_masks=(masks == "gt"))
    rec = load_recording(ep)
    if masks == "segment":
        from ditto_core.segment import segment_recording

        report(0.4, "segmenting the demonstration")
        seg = segment_recording(rec)
        for kind, frames in seg.masks.items():
            if frames:
                write_masks(ep, MaskKind(kind), frames)
        rec = load_recording(ep)
    report(0.8, "extracting the trajectory")
    traj = _extract(rec, None)
    traj_path.write_text(json.dumps(traj.model_dump(mode="json")))
    report(1.0, "demonstration ready")
    return DemoBundle(traj, rec, ep)
