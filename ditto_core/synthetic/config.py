"""Configuration and result types of the procedural RGB-D generator, and small pose helpers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ditto_core.recording import Recording

ShapeKind = Literal["box", "cylinder"]
_ID_TABLE, _ID_OBJECT, _ID_SECONDARY, _ID_HAND = 1, 2, 3, 4


@dataclass(frozen=True)
class Shape:
    """A textured body. ``size``: box full extents (x, y, z) metres; cylinder (diameter, diameter, height)."""

    kind: ShapeKind = "box"
    size: tuple[float, float, float] = (0.07, 0.05, 0.11)
    texture_seed: int = 1
    # base colour (RGB 0..1) the texture modulates
    tint: tuple[float, float, float] = (0.8, 0.5, 0.3)


@dataclass(frozen=True)
class SyntheticConfig:
    """Scene, motion and sensor parameters of :func:`make_sequence`."""

    width: int = 640
    height: int = 480
    fx: float = 600.0
    fy: float = 600.0
    num_frames: int = 40
    t_start: int = 8  # the hand holds the object from here ...
    t_stop: int = 32  # ... until here; the object moves in between
    # the manipulated object: a label-textured box (a cylinder, e.g. a can, works too)
    object: Shape = Shape("box", (0.08, 0.06, 0.12), texture_seed=1, tint=(0.8, 0.3, 0.25))
    # object centre on the table (x, y) in metres and yaw in radians at frame 0
    object_xy: tuple[float, float] = (-0.06, 0.0)
    object_yaw: float = 0.3
    secondary: Shape | None = Shape("cylinder", (0.12, 0.12, 0.06), texture_seed=7, tint=(0.3, 0.5, 0.8))
    secondary_xy: tuple[float, float] = (0.12, 0.05)
    # total object motion between t_start and t_stop: world translation (m) and rotation vector (rad, about its centre)
    motion_translation: tuple[float, float, float] = (0.10, 0.03, 0.09)
    motion_rotation: tuple[float, float, float] = (0.0, 0.35, 0.25)
    hand: bool = True
    # the hand's slip about the object's vertical (body z) axis while it holds it, rad per frame from t_start:
    # 0 = a rigid grasp; a re-gripping or sliding human hand is not fixed to the object
    hand_slip: float = 0.0
    # depth noise sigma = depth_noise * z^2 (metres; 0.0015 -> 0.7 mm at 0.7 m); fraction of depth dropouts
    depth_noise: float = 0.0015
    dropout: float = 0.01
    rgb_noise: float = 2.0  # sensor noise, grey levels
    camera_eye: tuple[float, float, float] = (0.0, -0.33, 0.36)
    camera_target: tuple[float, float, float] = (0.02, 0.02, 0.05)
    seed: int = 0


@dataclass(frozen=True)
class SyntheticSequence:
    """A rendered demonstration with ground truth.

    Attributes:
        recording: the lazily rendered :class:`Recording` with exact object/secondary/hand masks and time steps.
        T_cam_body: (N, 4, 4) true object body poses in the camera frame, per frame.
        T_cam_secondary: (4, 4) true secondary body pose in the camera frame, or None.
        T_cam_world: (4, 4) world -> camera.
        config: the generating configuration.
    """

    recording: Recording
    T_cam_body: np.ndarray
    T_cam_secondary: np.ndarray | None
    T_cam_world: np.ndarray
    config: SyntheticConfig


@dataclass(frozen=True)
class LiveScene:
    """One rendered live frame with the objects moved, plus the true demo->live transforms (camera frame)."""

    recording: Recording
    T_live_demo_object: np.ndarray
    T_live_demo_secondary: np.ndarray | None
    T_cam_body: np.ndarray
    T_cam_secondary: np.ndarray | None


def pose(R: np.ndarray | None = None, t: np.ndarray | tuple[float, ...] | None = None) -> np.ndarray:
    """(4, 4) transform from a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """``T_cam_world`` of a camera at ``eye`` looking at ``target`` (OpenCV axes: x right, y down, z forward)."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T_world_cam = pose(np.stack([x, y, z], axis=1), eye)
    return np.linalg.inv(T_world_cam)
