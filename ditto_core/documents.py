"""The documents that cross boundaries: TRAJ (an extracted demonstration trajectory) and WARPED
(that trajectory transferred to a live view). Defined once here; the CLI writes them as JSON files,
the API stores and returns them unchanged, the UI and viewer read them.

Transforms are nested 4x4 lists, metres, following ``T_a_b`` (maps points in frame b to frame a).
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

__all__ = ["IntrinsicsDoc", "StepMetrics", "TrajDocument", "WarpedDocument", "as_matrix", "as_nested"]

Matrix4 = Annotated[list[list[float]], Field(min_length=4, max_length=4)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]


def _check_se3(m: list[list[float]]) -> list[list[float]]:
    a = np.asarray(m, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise ValueError(f"expected a finite 4x4 matrix, got shape {a.shape}")
    if not np.allclose(a[3], [0, 0, 0, 1], atol=1e-6):
        raise ValueError(f"last row of a rigid transform must be [0, 0, 0, 1], got {a[3].tolist()}")
    R = a[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise ValueError("rotation block is not a proper rotation matrix")
    return m


def as_matrix(m: list[list[float]]) -> np.ndarray:
    """Nested list -> (4, 4) float64."""
    return np.asarray(m, dtype=np.float64)


def as_nested(T: np.ndarray) -> list[list[float]]:
    """(4, 4) array -> nested list of floats."""
    return [[float(x) for x in row] for row in np.asarray(T, dtype=np.float64)]


class IntrinsicsDoc(BaseModel):
    model_config = ConfigDict(extra="forbid")
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int


class StepMetrics(BaseModel):
    """Quality of one relative motion ``motions[t]``: frames ``frames[t] -> frames[t+1]``."""

    model_config = ConfigDict(extra="forbid")
    correspondences: int
    inliers: int
    inlier_ratio: float
    rmse: float = Field(description="RMSE of the inliers after the refit, metres")
    weak: bool = Field(
        description="the motion is unreliable: fewer inliers than the configured minimum, or contradicted by "
        "frame b's depth (free_space above the configured maximum)"
    )
    free_space: float = Field(
        default=0.0,
        description="fraction of the object's points (frame a) that the motion moves in front of surfaces frame b "
        "sees behind them, outside its object and hand masks (ditto_core.free_space); 0 for no evidence",
    )
    via: list[int] = Field(
        default_factory=list,
        description="intermediate frames the step was tracked through (empty: estimated directly)",
    )


class TrajDocument(BaseModel):
    """TRAJ: the object trajectory of one demonstration (paper Sec. III-A).

    ``T_cam_object[t]`` is the object pose at sampled frame ``frames[t]`` in the demo camera frame; the
    object frame has its origin at the object's point centroid at ``frames[0]`` and the camera's
    orientation, so ``T_cam_object[0]`` is a pure translation. ``motions[t]`` maps object points from
    ``frames[t]`` to ``frames[t+1]`` in the camera frame: ``T_cam_object[t+1] = motions[t] @ T_cam_object[t]``.
    """

    model_config = ConfigDict(extra="forbid")
    kind: str = "ditto.traj/v1"
    episode: str | None = Field(default=None, description="source of the demonstration (path or id)")
    frames: list[int] = Field(min_length=2)
    start_frame: int = Field(description="the hand-free start image used for warping (usually 0)")
    T_cam_object: list[Matrix4]
    motions: list[Matrix4]
    hand_in_object: Vec3 | None = Field(default=None, description="hand position in the object frame, metres")
    hand_frame: int | None = None
    has_secondary: bool
    inliers: list[int]
    inlier_ratio: list[float]
    rmse: list[float]
    steps: list[StepMetrics]
    method: str
    config: dict[str, object] = Field(default_factory=dict)
    intrinsics: IntrinsicsDoc
    bad_frames: list[int] = Field(default_factory=list)
    warnings: list[str] = Field(default_factory=list)
    timings: dict[str, float] = Field(default_factory=dict, description="seconds per stage")

    @field_validator("T_cam_object", "motions")
    @classmethod
    def _rigid(cls, v: list[list[list[float]]]) -> list[list[list[float]]]:
        for m in v:
            _check_se3(m)
        return v

    def model_post_init(self, __context: object) -> None:
        T = len(self.frames)
        for name, n in (
            ("T_cam_object", T),
            ("motions", T - 1),
            ("inliers", T - 1),
            ("inlier_ratio", T - 1),
            ("rmse", T - 1),
            ("steps", T - 1),
        ):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} must have {n} entries for {T} frames, got {len(getattr(self, name))}")

    def poses(self) -> np.ndarray:
        """(T, 4, 4) float64 ``T_cam_object``."""
        return np.asarray(self.T_cam_object, dtype=np.float64)


class WarpedDocument(BaseModel):
    """WARPED: a TRAJ transferred to a live observation (paper Sec. III-B).

    ``T_cam_object[t]`` is in the **live** camera frame with the same object-frame convention as TRAJ.
    ``T_live_demo_object`` maps demo-camera points of the manipulated object to the live camera frame.
    """

    model_config = ConfigDict(extra="forbid")
    kind: str = "ditto.warped/v1"
    traj_episode: str | None = None
    live: str | None = None
    frames: list[int]
    T_cam_object: list[Matrix4]
    T_cam_object_object_anchored: list[Matrix4]
    T_cam_object_secondary_anchored: list[Matrix4] | None = None
    T_live_demo_object: Matrix4
    T_live_demo_secondary: Matrix4 | None = None
    alpha: list[float]
    mixing: str = Field(
        description="'normalized' (official code, default) or 'gaussian' (paper); 'none' without a secondary object"
    )
    hand_cam: Vec3 | None = Field(default=None, description="warped hand position, live camera frame, metres")
    method: str
    detect: bool = False
    object_match: dict[str, float] = Field(default_factory=dict, description="correspondences/inliers/rmse")
    secondary_match: dict[str, float] | None = None
    object_box_live: list[int] | None = Field(default=None, description="x0, y0, x1, y1 in the live image")
    match_source: dict[str, str] = Field(
        default_factory=dict,
        description="per object kind ('object', 'secondary'), the path that produced its demo->live transform: "
        "'matcher' (feature matches + RANSAC), 'registration' (tabletop registration) or 'matcher+registration'",
    )
    intrinsics: IntrinsicsDoc
    warnings: list[str] = Field(default_factory=list)
    timings: dict[str, float] = Field(default_factory=dict, description="seconds per stage")

    @field_validator("T_cam_object", "T_cam_object_object_anchored")
    @classmethod
    def _rigid(cls, v: list[list[list[float]]]) -> list[list[list[float]]]:
        for m in v:
            _check_se3(m)
        return v

    def poses(self) -> np.ndarray:
        """(T, 4, 4) float64 live-camera ``T_cam_object``."""
        return np.asarray(self.T_cam_object, dtype=np.float64)


# --- RUN: one execution of a WARPED trajectory on the (simulated) robot (helper "robot") ---------


class PhaseOutcome(BaseModel):
    """One phase of a run as in the paper's failure analysis: ``ok`` and, when not, why."""

    model_config = ConfigDict(extra="forbid")
    ok: bool
    reason: str = ""


class RunPhases(BaseModel):
    """The four phases, in order: the warp, the grasp, the motion (IK, limits, collisions), the task."""

    model_config = ConfigDict(extra="forbid")
    warp: PhaseOutcome
    grasp: PhaseOutcome
    motion: PhaseOutcome
    task: PhaseOutcome


class JointWaypoint(BaseModel):
    """One sample of the arm's executed joint path: ``t`` seconds (simulated time from the start of the
    execution), ``q`` the 7 arm joint angles (rad), ``gripper`` the opening between the fingers (m)."""

    model_config = ConfigDict(extra="forbid")
    t: float
    q: Annotated[list[float], Field(min_length=7, max_length=7)]
    gripper: float


class GraspCandidate(BaseModel):
    """One ranked grasp candidate: ``T_cam_ee`` the tool centre point in the live camera frame,
    ``distance`` to the warped hand position (m; None without a hand), ``quality`` in [0, 1],
    ``width`` the fingers' opening (m), ``rank`` in the ranked list (0 = tried first)."""

    model_config = ConfigDict(extra="forbid")
    T_cam_ee: Matrix4
    distance: float | None = None
    quality: float = 0.0
    width: float = 0.0
    rank: int = 0

    @field_validator("T_cam_ee")
    @classmethod
    def _ee_se3(cls, m: list[list[float]]) -> list[list[float]]:
        return _check_se3(m)


class RunDocument(BaseModel):
    """RUN: the outcome of executing a WARPED document on the robot (paper Sec. III-C, IV-D).

    ``success`` is ``phases.task.ok``; a phase after a failed one is ``ok=False`` with reason
    ``"not attempted"``. ``metrics`` are numbers (seconds, metres, degrees; see docs/robot.md),
    ``video`` the MP4 path relative to the run directory (None when not rendered).
    """

    model_config = ConfigDict(extra="forbid")
    kind: str = "ditto.run/v1"
    task: str | None = None
    seed: int | None = None
    success: bool
    phases: RunPhases
    metrics: dict[str, float] = Field(default_factory=dict)
    grasp: dict[str, float | list[list[float]]] | None = Field(
        default=None, description="the chosen grasp: T_base_ee (4x4), width (m), quality, rank"
    )
    video: str | None = None
    warnings: list[str] = Field(default_factory=list)
    timings: dict[str, float] = Field(default_factory=dict, description="seconds per stage")
    T_cam_base: Matrix4 | None = Field(
        default=None, description="the arm base in the live camera frame (m); None when unknown"
    )
    joint_trajectory: list[JointWaypoint] = Field(
        default_factory=list, description="the executed joint path, subsampled to at most 200 samples"
    )
    grasp_candidates: list[GraspCandidate] = Field(
        default_factory=list, description="the best ranked grasps (at most 20, plus the chosen one), camera frame"
    )

    @field_validator("T_cam_base")
    @classmethod
    def _base_se3(cls, m: list[list[float]] | None) -> list[list[float]] | None:
        return None if m is None else _check_se3(m)


__all__ += ["PhaseOutcome", "RunPhases", "RunDocument", "JointWaypoint", "GraspCandidate"]
