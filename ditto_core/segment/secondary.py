"""The secondary object (container, target) by the paper's appendix heuristic.

Appendix "Secondary Object Segmentation": at the last time step of the manipulation, segment the
whole image (SAM there, the tabletop segments here), lift every segment to 3D and take the one with
the smallest minimal distance to the manipulated object's point cloud (0 when they touch).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ditto_core.camera import Intrinsics, lift_depth

__all__ = ["SecondaryChoice", "min_distance", "choose_secondary"]


@dataclass(frozen=True)
class SecondaryChoice:
    """Result of :func:`choose_secondary`.

    Attributes:
        index: index into the given segment masks of the chosen one, or None (no segment close enough).
        distances: (S,) metres, minimal 3D distance of every segment to the object (inf if no depth).
    """

    index: int | None
    distances: np.ndarray


def min_distance(points_a: np.ndarray, points_b: np.ndarray) -> float:
    """Smallest Euclidean distance in metres between two (N, 3) / (M, 3) point sets (inf if one is empty)."""
    a = np.asarray(points_a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(points_b, dtype=np.float64).reshape(-1, 3)
    a, b = a[np.isfinite(a).all(1)], b[np.isfinite(b).all(1)]
    if a.shape[0] == 0 or b.shape[0] == 0:
        return float("inf")
    d, _ = cKDTree(a).query(b, k=1)
    return float(np.min(d))


def _subsample(p: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return p if p.shape[0] <= n else p[rng.choice(p.shape[0], n, replace=False)]


def choose_secondary(
    segment_masks: Sequence[np.ndarray],
    depth: np.ndarray,
    K: Intrinsics,
    object_points: np.ndarray,
    *,
    max_distance: float = 0.05,
    max_points: int = 4000,
    seed: int = 0,
) -> SecondaryChoice:
    """Pick the segment nearest in 3D to the manipulated object (paper appendix heuristic).

    Args:
        segment_masks: (H, W) bool masks of the candidate segments at the last step (object and hand removed).
        depth: (H, W) float metres of that frame.
        K: intrinsics.
        object_points: (N, 3) metres, camera frame, the manipulated object's points at that frame.
        max_distance: metres; when every segment is farther, there is no secondary object (e.g. re-orienting).
    """
    rng = np.random.default_rng(seed)
    obj = _subsample(np.asarray(object_points, dtype=np.float64).reshape(-1, 3), max_points, rng)
    dists = np.full(len(segment_masks), np.inf)
    for i, m in enumerate(segment_masks):
        pts, _ = lift_depth(depth, K, m)
        dists[i] = min_distance(obj, _subsample(pts, max_points, rng))
    if dists.size == 0 or not np.isfinite(dists).any():
        return SecondaryChoice(None, dists)
    best = int(np.argmin(dists))
    return SecondaryChoice(best if dists[best] <= max_distance else None, dists)
