"""The warp layer of the 3D viewer: the live cloud and a warped trajectory, in the live camera frame.

Nodes (OpenCV axes, metres): ``/live/cloud``; ``/warp/blended``, ``/warp/object_anchored`` and
``/warp/secondary_anchored`` (the paths of the object's origin: green, blue, amber), ``/warp/frames``
(object frames along the blended path), ``/warp/hand`` (the warped hand) and, at the current step,
``/warp/current``. The robot run beside a warp is :class:`server.viewer.robot.RobotLayer`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from server.viewer.data import WarpScene
from server.viewer.robot import poses
from server.viewer.scene import COLORS, InitialCamera, SceneNodes, subsample, wxyz_pos

__all__ = ["WarpLayer"]

PATHS = {
    "blended": "T_cam_object",
    "object_anchored": "T_cam_object_object_anchored",
    "secondary_anchored": "T_cam_object_secondary_anchored",
}  # path name -> the WARPED document's (T, 4, 4) poses it draws


class WarpLayer:
    """Draws under ``/live`` and ``/warp``; ``doc`` is the shown WARPED document ({} when none)."""

    def __init__(self, nodes: SceneNodes, camera: InitialCamera) -> None:
        self.nodes = nodes
        self.camera = camera
        self.doc: dict[str, Any] = {}

    def show(self, ws: WarpScene) -> int | None:
        """Draw the warp (the initial camera aimed at the live cloud); its number of blended poses, or None."""
        scene = self.nodes.scene
        if ws.live_points is not None and ws.live_colors is not None:
            pts, cols = subsample(ws.live_points, ws.live_colors)
            self.camera.aim(pts, force=True)
            self.nodes.add("/live/cloud", lambda: scene.add_point_cloud("/live/cloud", pts, cols, point_size=0.003))
        doc = self.doc = ws.doc
        paths = {key: poses(doc.get(field)) for key, field in PATHS.items()}
        for key, T in paths.items():
            if T is None or len(T) < 2:
                continue
            self.nodes.add_path(f"/warp/{key}", T[:, :3, 3], COLORS[key])
        Tb = paths["blended"]
        if Tb is not None:
            wxyz = np.stack([wxyz_pos(t)[0] for t in Tb])
            self.nodes.add(
                "/warp/frames",
                lambda: scene.add_batched_axes(
                    "/warp/frames", wxyz, Tb[:, :3, 3], axes_length=0.03, axes_radius=0.0015
                ),
            )
        hand = doc.get("hand_cam")
        if hand is not None:
            self.nodes.add(
                "/warp/hand",
                lambda: scene.add_icosphere(
                    "/warp/hand", radius=0.012, color=COLORS["hand"], position=np.asarray(hand, dtype=np.float64)
                ),
            )
        return None if Tb is None else len(Tb)

    def summary(self, ws: WarpScene) -> str:
        """Markdown for the info panel: the live scene, the poses, the mixing and the object match."""
        doc = ws.doc
        om = doc.get("object_match") or {}
        return (
            f"Warp `{ws.warp_id}` onto live scene `{ws.live_name or '?'}`: "
            f"{len(doc.get('frames', []))} poses, mixing {doc.get('mixing', '?')}, "
            f"object match {om.get('inliers', '?')} inliers · paths: blended (green), "
            f"object-anchored (blue), secondary-anchored (amber)"
        )

    def show_step(self, step: int) -> int | None:
        """The object frame at blended pose ``step`` (clipped); that step, or None without a blended path."""
        Tb = poses(self.doc.get("T_cam_object"))
        if Tb is None:
            return None
        step = int(np.clip(step, 0, len(Tb) - 1))
        q, p = wxyz_pos(Tb[step])
        scene = self.nodes.scene
        self.nodes.add(
            "/warp/current",
            lambda: scene.add_frame("/warp/current", axes_length=0.06, axes_radius=0.003, wxyz=q, position=p),
        )
        return step
