"""The demonstration layer of the 3D viewer: a demo frame's cloud and an extracted trajectory.

Nodes, all in the demo camera frame (OpenCV axes, metres): ``/demo/cloud`` (the frame's points,
mask pixels tinted), and for a trajectory ``/traj/frames`` (object frames at every sampled frame),
``/traj/path`` (their origins), ``/traj/hand_path`` and, at the current step, ``/traj/current``,
``/traj/object_points`` (the object's points moved along the trajectory) and ``/traj/hand``.
The viewer owns the selection and the sliders; this layer only draws.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from server.viewer.data import ViewerData
from server.viewer.robot import poses
from server.viewer.scene import COLORS, InitialCamera, SceneNodes, subsample, wxyz_pos

__all__ = ["DemoLayer"]

log = logging.getLogger(__name__)


class DemoLayer:
    """Draws under ``/demo`` and ``/traj``; ``doc`` is the shown TRAJ document (None when none)."""

    def __init__(self, data: ViewerData, nodes: SceneNodes, camera: InitialCamera) -> None:
        self.data = data
        self.nodes = nodes
        self.camera = camera
        self.doc: dict[str, Any] | None = None
        self.object_points: np.ndarray | None = None  # (N, 3) demo camera frame at frames[0]

    def show_cloud(self, demo_id: int, index: int) -> None:
        """The point cloud of frame ``index`` of the demo (the initial camera aimed at the first one)."""
        cloud = self.data.frame_cloud(demo_id, index)
        pts, cols = subsample(cloud.points, cloud.colors)
        self.camera.aim(pts)
        scene = self.nodes.scene
        self.nodes.add("/demo/cloud", lambda: scene.add_point_cloud("/demo/cloud", pts, cols, point_size=0.003))

    def load(self, demo_id: int, trajectory_id: int) -> int:
        """Remove the trajectory shown, read ``trajectory_id``; its number of sampled frames (0: none usable)."""
        self.clear()
        doc = self.data.trajectory_document(trajectory_id)
        if doc is None or poses(doc.get("T_cam_object")) is None:
            return 0
        self.doc = doc
        frames = list(doc["frames"])
        # Object points at the first sampled frame (object mask, lifted), demo camera frame.
        try:
            self.object_points = self.data.object_points(demo_id, int(frames[0]))
        except (LookupError, KeyError, ValueError) as exc:
            log.warning("viewer: no object points for trajectory %s: %s", trajectory_id, exc)
        return len(frames)

    def clear(self) -> None:
        """Remove the trajectory's nodes and forget its document."""
        self.nodes.clear("/traj")
        self.doc = None
        self.object_points = None

    def summary(self, name: str, trajectory_id: int | None) -> str:
        """Markdown for the info panel: the demo's name and the trajectory's frames, RMSE and weak steps."""
        d = self.doc
        if d is None:
            return f"**{name}**: no trajectory extracted yet."
        steps = d.get("steps") or []
        weak = [i for i, st in enumerate(steps) if st.get("weak")]
        rmse = [float(st.get("rmse", 0.0)) * 1000 for st in steps]
        return (
            f"**{name}** · trajectory `{trajectory_id}` ({d.get('method', '')}): "
            f"{len(d['frames'])} sampled frames, mean RMSE {np.mean(rmse) if rmse else 0:.2f} mm"
            + (f", weak steps {weak}" if weak else "")
        )

    def show_trajectory(self) -> None:
        """The object frames, the path of their origin and the hand's path (nothing without a trajectory)."""
        d = self.doc
        if d is None:
            return
        T = poses(d["T_cam_object"])
        assert T is not None
        scene = self.nodes.scene
        wxyz = np.stack([wxyz_pos(t)[0] for t in T])
        pos = T[:, :3, 3]
        self.nodes.add(
            "/traj/frames",
            lambda: scene.add_batched_axes("/traj/frames", wxyz, pos, axes_length=0.03, axes_radius=0.0015),
        )
        if len(pos) >= 2:
            self.nodes.add(
                "/traj/path",
                lambda: scene.add_spline_catmull_rom(
                    "/traj/path", pos, color=COLORS["trajectory"], thickness=3.0, thickness_units="screen"
                ),
            )
        hand = d.get("hand_in_object")
        if hand is not None:
            h = np.append(np.asarray(hand, dtype=np.float64), 1.0)
            hp = (T @ h)[:, :3]
            if len(hp) >= 2:
                self.nodes.add(
                    "/traj/hand_path",
                    lambda: scene.add_spline_catmull_rom(
                        "/traj/hand_path", hp, color=COLORS["hand"], thickness=2.0, thickness_units="screen"
                    ),
                )

    def show_step(self, step: int) -> tuple[int, int] | None:
        """Draw step ``step`` (clipped to the trajectory); (that step, its demo frame), None without one."""
        d = self.doc
        if d is None:
            return None
        T = poses(d["T_cam_object"])
        assert T is not None
        step = int(np.clip(step, 0, len(T) - 1))
        scene = self.nodes.scene
        q, p = wxyz_pos(T[step])
        self.nodes.add(
            "/traj/current",
            lambda: scene.add_frame("/traj/current", axes_length=0.06, axes_radius=0.003, wxyz=q, position=p),
        )
        if self.object_points is not None:
            M = T[step] @ np.linalg.inv(T[0])
            moved = self.object_points @ M[:3, :3].T + M[:3, 3]
            moved, cols = subsample(moved, np.tile(np.asarray(COLORS["object"], np.uint8), (len(moved), 1)), 8000)
            self.nodes.add(
                "/traj/object_points",
                lambda: scene.add_point_cloud("/traj/object_points", moved, cols, point_size=0.004),
            )
        hand = d.get("hand_in_object")
        if hand is not None:
            hp = (T[step] @ np.append(np.asarray(hand, dtype=np.float64), 1.0))[:3]
            self.nodes.add(
                "/traj/hand",
                lambda: scene.add_icosphere("/traj/hand", radius=0.012, color=COLORS["hand"], position=hp),
            )
        return step, int(d["frames"][step])
