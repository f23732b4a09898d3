"""Free-space check of an estimated rigid motion between two RGB-D frames.

A motion ``T_b_a`` of an object is *contradicted* by frame b's depth where it puts object points in front of
surfaces that frame b sees *behind* them, outside the object: the camera would have to look through the
object there. A wrong motion of an untextured object that the flow matched consistently but falsely (a
fast lift of a small sponge: RANSAC keeps 98 % of its correspondences, the fit is 86 mm off) leaves many of its
points in such free space; the true motion leaves none, whatever occludes the object in frame b (the hand, a
container's wall, the object itself: those pixels are *nearer* than the moved point, not behind it).
"""

from __future__ import annotations

import cv2
import numpy as np

from ditto_core.camera import Intrinsics, lift_pixels, mask_bounds, valid_depth

__all__ = ["free_space_violation"]


def free_space_violation(
    depth_a: np.ndarray,
    mask_a: np.ndarray,
    T_b_a: np.ndarray,
    depth_b: np.ndarray,
    allowed_b: np.ndarray,
    K: Intrinsics,
    *,
    tolerance: float = 0.01,
    dilation: int = 3,
    max_points: int = 2000,
) -> float:
    """The fraction of frame a's object points that ``T_b_a`` moves into frame b's free space.

    Args:
        depth_a: (H, W) float depth of frame a, metres.
        mask_a: (H, W) bool object region of frame a.
        T_b_a: (4, 4) rigid motion, camera frame (``p_b = T_b_a @ p_a``).
        depth_b: (H, W) float depth of frame b, metres.
        allowed_b: (H, W) bool pixels of frame b where the object may appear (its mask there, with the hand
            holding it); grown by ``dilation`` pixels for the masks' boundary error.
        K: the intrinsics of both frames.
        tolerance: how far (metres) frame b's surface must lie behind a moved point to count as seen through.
        dilation: growth of ``allowed_b`` in pixels.
        max_points: at most this many of a's points are tested (an even subsample, deterministic).

    Returns:
        The violating fraction in [0, 1] of the points that land inside frame b with valid depth there; 0.0
        when none do (no evidence either way).
    """
    box = mask_bounds(mask_a)
    if box is None:
        return 0.0
    x0, y0, x1, y1 = box
    da = np.asarray(depth_a)[y0:y1, x0:x1]
    v, u = np.nonzero(valid_depth(da) & np.asarray(mask_a[y0:y1, x0:x1], dtype=bool))
    if len(u) == 0:
        return 0.0
    if len(u) > max_points:
        keep = np.linspace(0, len(u) - 1, max_points).astype(np.int64)
        u, v = u[keep], v[keep]
    pts = lift_pixels(np.stack([u + x0, v + y0], axis=1), da[v, u], K)
    T = np.asarray(T_b_a, dtype=np.float64)
    q = pts @ T[:3, :3].T + T[:3, 3]
    z = q[:, 2]
    front = z > 1e-6
    if not front.any():
        return 0.0
    q, z = q[front], z[front]
    u = np.rint(K.fx * q[:, 0] / z + K.cx).astype(np.int64)
    v = np.rint(K.fy * q[:, 1] / z + K.cy).astype(np.int64)
    H, W = depth_b.shape[:2]
    inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    if not inside.any():
        return 0.0
    u, v, z = u[inside], v[inside], z[inside]
    d = np.asarray(depth_b, dtype=np.float64)[v, u]
    seen = np.isfinite(d) & (d > 0)
    if not seen.any():
        return 0.0
    # allowed_b grown by `dilation` px, on the box of the landing pixels only (the same values there)
    x0, x1 = max(int(u.min()) - dilation, 0), min(int(u.max()) + dilation + 1, W)
    y0, y1 = max(int(v.min()) - dilation, 0), min(int(v.max()) + dilation + 1, H)
    allowed: np.ndarray = np.asarray(allowed_b[y0:y1, x0:x1], dtype=np.uint8)
    if dilation > 0:
        kernel = np.ones((2 * dilation + 1, 2 * dilation + 1), np.uint8)
        allowed = cv2.dilate(allowed, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    through = seen & (d > z + tolerance) & (allowed[v - y0, u - x0] == 0)
    return float(through.sum()) / float(seen.sum())
