"""Scene bookkeeping of the 3D viewer: the named viser nodes shown now, colours, and pose helpers.

Every node the viewer adds goes through :class:`SceneNodes`, so replacing a node removes the old one and
``nodes`` (shared with :class:`server.viewer.ViewerHandle`) always lists exactly what is on screen.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

__all__ = ["COLORS", "NONE", "InitialCamera", "SceneNodes", "gripper_lines", "subsample", "wxyz_pos"]

NONE = "(none)"
COLORS: dict[str, tuple[int, int, int]] = {
    "object": (37, 99, 235),
    "secondary": (234, 179, 8),
    "hand": (219, 39, 119),
    "trajectory": (239, 68, 68),
    "object_anchored": (37, 99, 235),
    "secondary_anchored": (234, 179, 8),
    "blended": (22, 163, 74),
    "grasp": (148, 163, 184),
    "chosen_grasp": (22, 163, 74),
}
MAX_POINTS = 60_000  # most points of one cloud sent to the browser


def wxyz_pos(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4, 4) rigid transform -> (wxyz quaternion, position) for viser."""
    return vtf.SO3.from_matrix(np.asarray(T[:3, :3], dtype=np.float64)).wxyz, np.asarray(T[:3, 3], dtype=np.float64)


def subsample(points: np.ndarray, colors: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """At most ``n`` of the (N, 3) points and their (N, 3) colours, evenly spread over the input order."""
    if len(points) <= n:
        return points, colors
    idx = np.linspace(0, len(points) - 1, n).astype(np.int64)
    return points[idx], colors[idx]


def gripper_lines(T: np.ndarray, width: float = 0.08, depth: float = 0.05) -> np.ndarray:
    """(N, 4, 4) tool-centre poses -> (N * 4, 2, 3) line segments of an open parallel gripper:
    the approach stem along -z behind the tcp, the palm along y, the two fingers along +z."""
    h = width / 2
    local = np.array(
        [
            [[0, 0, -2 * depth], [0, 0, -depth]],  # stem
            [[0, -h, -depth], [0, h, -depth]],  # palm
            [[0, -h, -depth], [0, -h, 0]],  # finger
            [[0, h, -depth], [0, h, 0]],  # finger
        ],
        dtype=np.float64,
    )
    seg = np.einsum("nij,skj->nski", T[:, :3, :3], local) + T[:, None, None, :3, 3]
    return seg.reshape(-1, 2, 3).astype(np.float32)


class SceneNodes:
    """The viewer's named scene nodes: ``add`` replaces a node of the same name, ``clear`` removes a subtree."""

    def __init__(self, server: viser.ViserServer, nodes: dict[str, Any]) -> None:
        self.server = server
        self.scene = server.scene
        self.nodes = nodes

    def add(self, name: str, make: Callable[[], Any]) -> Any:
        """Remove the node ``name`` if shown, then add (and remember) what ``make`` creates."""
        old = self.nodes.pop(name, None)
        if old is not None:
            old.remove()
        h = make()
        self.nodes[name] = h
        return h

    def add_path(self, name: str, points: np.ndarray, color: tuple[int, int, int], width: float = 3.0) -> None:
        """A Catmull-Rom polyline through the (N, 3) points, ``width`` screen pixels thick."""
        scene = self.scene
        self.add(
            name,
            lambda: scene.add_spline_catmull_rom(name, points, color=color, thickness=width, thickness_units="screen"),
        )

    def clear(self, prefix: str) -> None:
        """Remove every node whose name starts with ``prefix``."""
        for name in [n for n in self.nodes if n.startswith(prefix)]:
            self.nodes.pop(name).remove()


class InitialCamera:
    """Where browsers start looking: aimed once, at the first cloud shown, unless ``force``d again."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.aimed = False

    def aim(self, points: np.ndarray, *, force: bool = False) -> None:
        """Look at the (N, 3) cloud from just behind the recording camera (OpenCV: +z forward, -y up)."""
        if len(points) == 0 or (self.aimed and not force):
            return
        self.aimed = True
        target = np.median(points, axis=0)
        eye = np.array([0.0, -0.15, -0.25])
        # Browsers that connect from now on start there (a connected client's camera is its own).
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = eye, target, (0.0, -1.0, 0.0)
