"""Where a trajectory is anchored (paper Sec. III-A): the object frame's origin at the first sampled frame, and
the hand position ("Hand Position Extraction") expressed in that frame. Used by
:func:`ditto_core.trajectory.extract_trajectory`; :func:`hand_position` is re-exported there.
"""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics, lift_depth, lift_pixels
from ditto_core.errors import InvalidRecording
from ditto_core.recording import MaskKind, Recording
from ditto_core.sampling import tracking_mask

__all__ = ["object_origin", "hand_position", "hand_in_object"]


def object_origin(
    recording: Recording, frame: int, depth: np.ndarray, min_object_pixels: int, warnings: list[str]
) -> np.ndarray:
    """``T_cam_object`` (4, 4) at ``frame`` (the first sampled one, with its (H, W) depth in metres): a pure
    translation to the centroid of the object's points (docs/conventions.md), camera orientation.

    An object showing fewer than ``min_object_pixels`` valid points uses the object and the hand holding it (the
    tracked region, :func:`tracking_mask`) when that has more, with a warning appended to ``warnings``.

    Raises:
        InvalidRecording: the object mask is missing (by name) or has no valid depth.
    """
    K = recording.intrinsics
    mask0 = recording.mask(MaskKind.OBJECT, frame)
    if (mask0 is None or not mask0.any()) and tracking_mask(recording, frame, min_object_pixels)[0] is None:
        mask0 = recording.require_mask(MaskKind.OBJECT, frame)  # raises, naming the missing mask
    pts0, _ = lift_depth(depth, K, mask0) if mask0 is not None else (np.zeros((0, 3)), None)
    if pts0.shape[0] < max(1, min_object_pixels):
        m_track, _ = tracking_mask(recording, frame, min_object_pixels)
        if m_track is not None:
            pts_t, _ = lift_depth(depth, K, m_track)
            if pts_t.shape[0] > pts0.shape[0]:
                warnings.append(
                    f"the object is nearly hidden at frame {frame}: the object frame's origin is the centroid "
                    "of the object and the hand holding it"
                )
                pts0 = pts_t
    if pts0.shape[0] == 0:
        raise InvalidRecording(f"{recording.source}: no valid depth inside the object mask of frame {frame}")
    T0 = np.eye(4)
    T0[:3, 3] = pts0.mean(axis=0)
    return T0


def hand_position(
    hand_mask: np.ndarray, depth: np.ndarray, K: Intrinsics, *, max_window: int = 40
) -> tuple[np.ndarray | None, int]:
    """The hand position (3,) metres in the camera frame, and the window half-size used.

    The centre of the hand mask (mean pixel) is lifted with depth; while no valid depth lies in the square
    window around it, the window grows by one pixel (as in the paper's code). Only hand-mask pixels count, so
    a growing window does not pick up the object or the table. ``(None, -1)`` when none is found.
    """
    vs, us = np.nonzero(hand_mask)
    if vs.size == 0:
        return None, -1
    uc, vc = int(round(us.mean())), int(round(vs.mean()))
    h, w = depth.shape
    valid = np.isfinite(depth) & (depth > 0) & hand_mask
    for r in range(max_window + 1):
        v0, v1, u0, u1 = max(0, vc - r), min(h, vc + r + 1), max(0, uc - r), min(w, uc + r + 1)
        win = valid[v0:v1, u0:u1]
        if win.any():
            vv, uu = np.nonzero(win)
            uv = np.stack([uu + u0, vv + v0], axis=1)
            pts = lift_pixels(uv, depth[vv + v0, uu + u0], K)
            return np.nanmean(pts, axis=0), r
    return None, -1


def hand_in_object(
    recording: Recording, frame: int, depth: np.ndarray, T_cam_object: np.ndarray, max_window: int,
    warnings: list[str],
) -> tuple[list[float] | None, int | None]:  # fmt: skip
    """The hand position at ``frame`` (t_start, with its (H, W) depth in metres) in the object frame
    (``T_cam_object`` (4, 4) at that frame, a pure translation), metres, and ``frame``; ``(None, None)``, with a
    warning appended to ``warnings``, when there is no hand mask or no valid depth near its centre."""
    mask = recording.mask(MaskKind.HAND, frame)
    if mask is None or not mask.any():
        warnings.append(f"no hand mask at frame {frame}: hand position unknown")
        return None, None
    p, _ = hand_position(mask, depth, recording.intrinsics, max_window=max_window)
    if p is None:
        warnings.append(f"no valid depth near the hand-mask centre at frame {frame}: hand position unknown")
        return None, None
    return [float(x) for x in (p - T_cam_object[:3, 3])], frame
