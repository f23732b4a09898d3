"""What the 3D viewer reads from the database and the blob store, as plain arrays and dicts.

The viewer (:mod:`server.viewer`) draws; this module only queries. Points are in the camera frame of
the recording (OpenCV axes, metres); colours are (N, 3) uint8.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select

from ditto_core.camera import Intrinsics, lift_depth
from server.services.media import decode_depth, decode_mask, decode_rgb
from server.services.recordings import row_intrinsics
from server.viewer.scene import COLORS
from storage.blobs import BlobStore
from storage.db import Database
from storage.models import Demo, Frame, LiveScene, Mask, Run, Trajectory, WarpResult

__all__ = ["FrameCloud", "ViewerData", "WarpScene"]

SimKey = tuple[str, int, tuple[int, int]]


@dataclass(frozen=True)
class FrameCloud:
    """One demo frame lifted: points (N, 3) m, colours (N, 3) uint8 tinted by mask kind, masks (H, W) bool."""

    points: np.ndarray
    colors: np.ndarray
    masks: dict[str, np.ndarray]
    bad: bool


@dataclass(frozen=True)
class WarpScene:
    """A warp result with what the viewer shows beside it.

    Attributes:
        doc: the WARPED document; run_doc: the latest run's RUN document ({} when none ran).
        trajectory_id, demo_id: where the warp comes from (demo_id None when its trajectory is gone).
        live_name: the live scene's name; live_points/live_colors: its lifted cloud (None when gone).
        sim_key: (task, seed, (width, height)) of a simulated live scene, else None.
    """

    warp_id: int
    doc: dict[str, Any]
    run_doc: dict[str, Any]
    trajectory_id: int
    demo_id: int | None
    live_name: str | None
    live_points: np.ndarray | None
    live_colors: np.ndarray | None
    sim_key: SimKey | None


class ViewerData:
    """Read-only queries of the viewer (and the one write it makes: a frame's ``bad`` flag)."""

    def __init__(self, db: Database, blobs: BlobStore) -> None:
        self.db = db
        self.blobs = blobs

    def demos(self) -> tuple[list[tuple[int, str]], tuple[Any, ...]]:
        """(id, name) of every demo, and a signature that changes when demos, trajectories or warps change."""
        with self.db.read() as s:
            demos = [(int(i), str(n)) for i, n in s.execute(select(Demo.id, Demo.name).order_by(Demo.id)).all()]
            signature = (
                tuple(demos),
                tuple(s.execute(select(Trajectory.id).order_by(Trajectory.id)).scalars()),
                tuple(s.execute(select(WarpResult.id).order_by(WarpResult.id)).scalars()),
            )
        return demos, signature

    def demo(self, demo_id: int) -> tuple[int, str] | None:
        """(frame count, name) of a demo, None when it does not exist."""
        with self.db.read() as s:
            demo = s.get(Demo, demo_id)
            return None if demo is None else (int(demo.num_frames), str(demo.name))

    def trajectory_options(self, demo_id: int) -> list[str]:
        """'id: method' of the demo's trajectories, oldest first."""
        with self.db.read() as s:
            rows = s.execute(
                select(Trajectory.id, Trajectory.method).where(Trajectory.demo_id == demo_id).order_by(Trajectory.id)
            ).all()
        return [f"{i}: {m}" for i, m in rows]

    def warp_options(self, trajectory_id: int | None) -> list[str]:
        """'id: live L' of the trajectory's warp results, oldest first."""
        if trajectory_id is None:
            return []
        with self.db.read() as s:
            rows = s.execute(
                select(WarpResult.id, WarpResult.live_id)
                .where(WarpResult.trajectory_id == trajectory_id)
                .order_by(WarpResult.id)
            ).all()
        return [f"{i}: live {lv}" for i, lv in rows]

    def trajectory_document(self, trajectory_id: int) -> dict[str, Any] | None:
        """The TRAJ document of a trajectory, None when it does not exist."""
        with self.db.read() as s:
            traj = s.get(Trajectory, trajectory_id)
            return dict(traj.document) if traj is not None else None

    def _frame_row(self, demo_id: int, index: int) -> tuple[Intrinsics, Frame, list[tuple[str, str]]]:
        with self.db.read() as s:
            demo = s.get(Demo, demo_id)
            frame = s.execute(select(Frame).where(Frame.demo_id == demo_id, Frame.index == index)).scalar_one_or_none()
            if demo is None or frame is None:
                raise LookupError(f"demo {demo_id} has no frame {index}")
            masks = [
                (str(k), str(sha)) for k, sha in s.execute(select(Mask.kind, Mask.sha).where(Mask.frame_id == frame.id))
            ]
            s.expunge(frame)
            return row_intrinsics(demo), frame, masks

    def frame_cloud(self, demo_id: int, index: int) -> FrameCloud:
        """The demo frame lifted to colour points, mask pixels tinted. Raises LookupError for a missing frame."""
        K, frame, mask_rows = self._frame_row(demo_id, index)
        rgb = decode_rgb(self.blobs.read(frame.rgb_sha))
        depth = decode_depth(self.blobs.read(frame.depth_sha))
        masks = {k: decode_mask(self.blobs.read(sha), depth.shape) for k, sha in mask_rows}
        pts, uv = lift_depth(depth, K)
        cols = rgb[uv[:, 1], uv[:, 0]].astype(np.float64)
        for kind, m in masks.items():
            inside = m[uv[:, 1], uv[:, 0]]
            cols[inside] = 0.45 * cols[inside] + 0.55 * np.asarray(COLORS.get(kind, (255, 0, 0)), dtype=np.float64)
        return FrameCloud(pts, cols.astype(np.uint8), masks, bool(frame.bad))

    def object_points(self, demo_id: int, index: int) -> np.ndarray | None:
        """(N, 3) points inside the frame's object mask (None without a mask or valid depth)."""
        K, frame, mask_rows = self._frame_row(demo_id, index)
        sha = dict(mask_rows).get("object")
        if sha is None:
            return None
        depth = decode_depth(self.blobs.read(frame.depth_sha))
        obj, _ = lift_depth(depth, K, decode_mask(self.blobs.read(sha), depth.shape))
        return obj if len(obj) else None

    def frame_bad(self, demo_id: int, index: int) -> bool:
        """The frame's ``bad`` flag (False when the frame does not exist)."""
        with self.db.read() as s:
            frame = s.execute(select(Frame).where(Frame.demo_id == demo_id, Frame.index == index)).scalar_one_or_none()
            return bool(frame.bad) if frame is not None else False

    def toggle_bad(self, demo_id: int, index: int) -> bool:
        """Flip the frame's ``bad`` flag in the database; returns the new value."""
        with self.db.write() as s:
            frame = s.execute(select(Frame).where(Frame.demo_id == demo_id, Frame.index == index)).scalar_one()
            frame.bad = not frame.bad
            return bool(frame.bad)

    def warp_scene(self, warp_id: int) -> WarpScene | None:
        """The warp result, its latest run, its live cloud; None when the warp does not exist."""
        with self.db.read() as s:
            warp = s.get(WarpResult, warp_id)
            if warp is None:
                return None
            doc = dict(warp.document)
            traj = s.get(Trajectory, warp.trajectory_id)
            live = s.get(LiveScene, warp.live_id)
            run = s.execute(select(Run).where(Run.warp_id == warp_id).order_by(Run.id.desc())).scalars().first()
            run_doc = dict(run.document) if run is not None else {}
            live_data = (row_intrinsics(live), live.rgb_sha, live.depth_sha, live.name) if live is not None else None
            sim_key: SimKey | None = (
                (str(live.task), int(live.seed or 0), (int(live.width), int(live.height)))
                if live is not None and live.source == "simulated" and live.task
                else None
            )
            trajectory_id = int(warp.trajectory_id)
            demo_id = int(traj.demo_id) if traj is not None else None
        pts = cols = None
        if live_data is not None:
            K, rgb_sha, depth_sha, _ = live_data
            rgb = decode_rgb(self.blobs.read(rgb_sha))
            depth = decode_depth(self.blobs.read(depth_sha))
            pts, uv = lift_depth(depth, K)
            cols = rgb[uv[:, 1], uv[:, 0]]
        return WarpScene(
            warp_id=warp_id,
            doc=doc,
            run_doc=run_doc,
            trajectory_id=trajectory_id,
            demo_id=demo_id,
            live_name=None if live_data is None else str(live_data[3]),
            live_points=pts,
            live_colors=cols,
            sim_key=sim_key,
        )
