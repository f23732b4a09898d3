"""The revealed side of a part that has turned away from the camera (a door swung past edge-on).

A track's model is the surface frame 0 showed. Rotated far enough, that surface faces away from the camera
and the pixels over it show the part's other side, which no frame saw before: it lies *in front of* the
rendered (back-facing) model by about the part's thickness, so the rendered depth test rejects it and the
mask keeps only the edge strip. Here the model points' frame-0 normals (towards the camera) are turned with
the pose; where the nearest rendered point faces away and the measured depth lies in front of it by at most
a part's thickness (``slab``), the measured surface is the part's other side and becomes the rendered one.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ditto_core.camera import Intrinsics, valid_depth

__all__ = ["point_normals", "reveal_back_side"]


def point_normals(points: np.ndarray, k: int = 10) -> np.ndarray:
    """(N, 3) unit normals of (N, 3) camera-frame points (metres), by PCA of each point's ``k`` nearest
    neighbours, oriented towards the camera (``n . p < 0``). Fewer than 3 points: zeros."""
    n = points.shape[0]
    if n < 3:
        return np.zeros((n, 3))
    _, idx = cKDTree(points).query(points, k=min(k, n))
    nb = points[idx]  # (N, k, 3)
    d = nb - nb.mean(axis=1, keepdims=True)
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", d, d))
    nrm = vecs[:, :, 0]  # the smallest eigenvalue's vector
    flip = np.einsum("ij,ij->i", nrm, points) > 0
    nrm[flip] *= -1
    return nrm


def reveal_back_side(
    points_t: np.ndarray,
    normals_t: np.ndarray,
    zbuf: np.ndarray,
    depth: np.ndarray,
    K: Intrinsics,
    *,
    close: int,
    on_tolerance: float,
    tolerance: float,
    slab: float,
    min_back: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels showing the other side of a part whose modelled surface faces away from the camera.

    Args:
        points_t: (N, 3) the model at frame t, camera frame, metres; ``normals_t`` (N, 3) its normals turned
            with the pose (unit, frame-0 orientation towards the camera).
        zbuf: (H, W) float the whole model's z-buffer at t (:func:`~ditto_core.segment.propagate.render_points`).
        depth: (H, W) metres.
        close: the splat closing kernel (px) of ``render_points``.
        on_tolerance: metres (+ 0.01 m per m^2): the measured depth lies *on* the back-facing surface (a thin
            part, a door's other face a few mm away).
        tolerance: metres (+ 0.02 m per m^2), the rendered depth test's; ``slab``: metres, how far in front
            of the back-facing surface the other side of a thick part may lie (longer along a grazing ray).
        min_back: the share of the model's points that must face away (the frame-0 surface has turned away,
            not a few points with noisy normals at an edge or a handle, which would move the outline).

    Returns:
        (on, front), (H, W) bool each, where a back-facing model point is the nearest rendered one and the
        depth is valid: ``on`` within ``on_tolerance`` of it, ``front`` in front of it by more than
        ``tolerance`` and less than ``slab``. Both empty when less than ``min_back`` of the model faces away.
    """
    from ditto_core.segment.propagate import render_points

    h, w = depth.shape
    empty = np.zeros((h, w), dtype=bool)
    back = np.einsum("ij,ij->i", normals_t, points_t) > 0
    if not back.any() or float(back.mean()) < min_back:
        return empty, empty
    sil_b, zb_b = render_points(points_t[back], K, close)
    vd = valid_depth(depth)
    with np.errstate(invalid="ignore"):
        z2 = np.where(np.isfinite(zb_b), zb_b, 0.0) ** 2
        nearest = sil_b & vd & (zb_b <= zbuf + tolerance + 0.02 * z2)
        on = nearest & (np.abs(depth - zb_b) < on_tolerance + 0.01 * z2)
        front = nearest & (depth < zb_b - tolerance - 0.02 * z2) & (depth > zb_b - slab)
    return on, front
