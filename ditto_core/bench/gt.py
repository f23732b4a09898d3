"""Ground truth of a rendered episode (``<episode>/gt/``), read by the evaluation and the tests only.

Layout::

    gt/ground_truth.json          poses, timing, hand positions (see :class:`GroundTruth`)
    gt/scene.json                 the SceneSpec of the episode (ditto_core.scenes.load_scene_file)
    gt/masks/{object,secondary,hand}/%05d.png   8-bit masks, non-zero = inside

Frames: every pose is in the episode's (OpenCV) camera frame; ``T_cam_object`` uses the object *body*
frame of the scene; ``T_cam_object_pipeline`` uses the pipeline's convention (origin at the centroid of the
visible object points at ``pipeline_anchor_frame``, identity rotation there), so it can be compared with a
TRAJ document's ``T_cam_object`` directly. Camera-frame relative motions ``T(t+1) T(t)^-1`` are the same in
both conventions.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ditto_core.errors import InvalidRecording
from ditto_core.recording import MaskKind, Recording

__all__ = ["GroundTruth", "load_ground_truth", "has_ground_truth", "load_gt_mask", "with_gt_masks", "pipeline_poses"]


@dataclass(frozen=True)
class GroundTruth:
    """Per-frame ground truth of one episode (N frames); arrays are float64 unless stated."""

    task: str
    num_frames: int
    t_grasp: int
    t_release: int
    T_cam_world: np.ndarray  # (4, 4)
    T_cam_object: np.ndarray  # (N, 4, 4) object body frame
    T_cam_secondary: np.ndarray | None  # (N, 4, 4)
    T_cam_object_pipeline: np.ndarray  # (N, 4, 4)
    pipeline_anchor_frame: int
    object_centroid_cam: np.ndarray  # (N, 3), NaN where the object is not visible
    hand_cam: np.ndarray  # (N, 3) palm centre, NaN while the hand is out of view
    hand_grasp_cam: np.ndarray  # (N, 3) grasp centre of the hand frame
    hand_visible: np.ndarray  # (N,) bool
    joint_value: np.ndarray | None  # (N,)
    object_pixels: np.ndarray  # (N,) int, visible object pixels
    episode_dir: Path

    def motion(self, a: int, b: int) -> np.ndarray:
        """(4, 4) camera-frame rigid motion of the object from frame ``a`` to ``b``: p_b = M p_a."""
        return self.T_cam_object[b] @ np.linalg.inv(self.T_cam_object[a])


def has_ground_truth(episode_dir: str | Path) -> bool:
    return (Path(episode_dir) / "gt" / "ground_truth.json").is_file()


def _nan_rows(rows: list, dim: int) -> np.ndarray:
    return np.array([[np.nan] * dim if r is None else r for r in rows], dtype=np.float64)


def load_ground_truth(episode_dir: str | Path) -> GroundTruth:
    """Read ``<episode_dir>/gt/ground_truth.json``."""
    p = Path(episode_dir) / "gt" / "ground_truth.json"
    if not p.is_file():
        raise InvalidRecording(f"{episode_dir}: no ground truth (expected {p})")
    d = json.loads(p.read_text())
    sec = d.get("T_cam_secondary")
    jv = d.get("joint_value")
    return GroundTruth(
        task=d["task"],
        num_frames=int(d["num_frames"]),
        t_grasp=int(d["t_grasp"]),
        t_release=int(d["t_release"]),
        T_cam_world=np.asarray(d["T_cam_world"], dtype=np.float64),
        T_cam_object=np.asarray(d["T_cam_object"], dtype=np.float64),
        T_cam_secondary=None if sec is None else np.asarray(sec, dtype=np.float64),
        T_cam_object_pipeline=np.asarray(d["T_cam_object_pipeline"], dtype=np.float64),
        pipeline_anchor_frame=int(d["pipeline_anchor_frame"]),
        object_centroid_cam=_nan_rows(d["object_centroid_cam"], 3),
        hand_cam=_nan_rows(d["hand_cam"], 3),
        hand_grasp_cam=_nan_rows(d["hand_grasp_cam"], 3),
        hand_visible=np.asarray(d["hand_visible"], dtype=bool),
        joint_value=None if jv is None else np.asarray(jv, dtype=np.float64),
        object_pixels=np.asarray(d["object_pixels"], dtype=np.int64),
        episode_dir=Path(episode_dir),
    )


def pipeline_poses(gt: GroundTruth, anchor: int) -> np.ndarray:
    """(N, 4, 4) GT object poses in the pipeline convention anchored at frame ``anchor`` (origin at the GT
    visible-point centroid there, identity rotation there)."""
    c = gt.object_centroid_cam[anchor]
    if not np.all(np.isfinite(c)):
        c = gt.T_cam_object[anchor][:3, 3]
    A = np.eye(4)
    A[:3, 3] = c
    return gt.T_cam_object @ np.linalg.inv(gt.T_cam_object[anchor]) @ A


def load_gt_mask(episode_dir: str | Path, kind: MaskKind | str, frame: int) -> np.ndarray | None:
    """(H, W) bool GT mask, or None when the episode has none of that kind."""
    import cv2

    p = Path(episode_dir) / "gt" / "masks" / MaskKind(kind).value / f"{int(frame):05d}.png"
    if not p.is_file():
        return None
    m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
    if m is None:
        raise InvalidRecording(f"unreadable mask {p}")
    return m > 0


def with_gt_masks(recording: Recording, episode_dir: str | Path) -> Recording:
    """The recording with its masks replaced by the GT masks (the evaluation's "verified masks")."""
    ep = Path(episode_dir)

    def _mask(kind: MaskKind, i: int) -> np.ndarray | None:
        return load_gt_mask(ep, kind, i)

    return replace(recording, load_mask=_mask)
