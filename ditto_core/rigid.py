"""Robust rigid registration of 3D point correspondences (paper Sec. III-A, "Object Pose Extraction").

Least-squares rigid fit by SVD (Arun et al. 1987, with the reflection fix of Umeyama 1991), inside a
vectorised RANSAC over 3-point minimal sets (Fischler & Bolles 1981) with the paper code's 5 mm inlier
threshold, followed by refits on the inliers; optional point-to-point ICP refinement with open3d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ditto_core.errors import InvalidConfig, TrackingFailed

__all__ = ["RigidFit", "kabsch", "fit_rigid_ransac", "refine_icp", "transform_points", "rotation_angle"]


@dataclass(frozen=True)
class RigidFit:
    """Result of a rigid fit.

    Attributes:
        T_b_a: (4, 4) float64 rigid transform mapping points of set a onto set b (``p_b = T_b_a @ p_a``), metres.
        inliers: (N,) bool, the correspondences within the threshold after the final refit.
        rmse: root-mean-square residual of the inliers, metres (NaN when there are none).
    """

    T_b_a: np.ndarray
    inliers: np.ndarray
    rmse: float

    @property
    def num_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))

    @property
    def inlier_ratio(self) -> float:
        n = int(self.inliers.shape[0])
        return self.num_inliers / n if n else 0.0


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) transform to (N, 3) points."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    # einsum, not ``@``: OpenBLAS threading makes (N, 3) @ (3, 3) ~10x slower on a busy machine
    return np.einsum("ij,nj->ni", T[:3, :3], p) + T[:3, 3]


def rotation_angle(R: np.ndarray) -> float:
    """Angle in radians of a (3, 3) rotation (or the rotation block of a (4, 4) transform)."""
    R = np.asarray(R, dtype=np.float64)[:3, :3]
    # atan2 of (sin, cos) is accurate near 0 and pi, unlike arccos of the trace alone
    s = 0.5 * np.linalg.norm([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    c = 0.5 * (np.trace(R) - 1.0)
    return float(np.arctan2(s, c))


def _batched_kabsch(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (K, 3, 3) and translations (K, 3) minimising sum |R a + t - b|^2 for each of K point sets.

    A, B: (K, n, 3). Reflection-safe: the sign of the smallest singular direction is flipped when the
    unconstrained solution would be a reflection (det = -1), so every R is a proper rotation.
    """
    ca = A.mean(axis=1, keepdims=True)
    cb = B.mean(axis=1, keepdims=True)
    H = np.einsum("kni,knj->kij", A - ca, B - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("kji,klj->kil", Vt, U)))  # det(V U^T)
    d[d == 0] = 1.0
    D = np.zeros_like(H)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    R = np.einsum("kji,kjl,kml->kim", Vt, D, U)  # V D U^T
    t = cb[:, 0] - np.einsum("kij,kj->ki", R, ca[:, 0])
    return R, t


def kabsch(points_a: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Least-squares rigid transform (Arun 1987) mapping (N, 3) ``points_a`` onto (N, 3) ``points_b``.

    Returns:
        (4, 4) float64 ``T_b_a`` with a proper rotation (never a reflection), metres.
    """
    a = np.asarray(points_a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(points_b, dtype=np.float64).reshape(-1, 3)
    if a.shape != b.shape or a.shape[0] < 3:
        raise TrackingFailed(f"a rigid fit needs >= 3 matching point pairs, got {a.shape[0]} and {b.shape[0]}")
    R, t = _batched_kabsch(a[None], b[None])
    T = np.eye(4)
    T[:3, :3] = R[0]
    T[:3, 3] = t[0]
    return T


def fit_rigid_ransac(
    points_a: np.ndarray,
    points_b: np.ndarray,
    *,
    threshold: float = 0.005,
    max_iterations: int = 1000,
    min_iterations: int = 64,
    confidence: float = 0.999,
    max_points: int | None = 2000,
    refine_iterations: int = 5,
    batch_size: int = 64,
    seed: int = 0,
) -> RigidFit:
    """RANSAC over 3-point minimal sets + SVD refits on the inliers.

    Args:
        points_a: (N, 3) float metres, e.g. object points at frame t (camera frame); NaN rows are ignored.
        points_b: (N, 3) float metres, the corresponding points at frame t+1.
        threshold: inlier distance |T p_a - p_b| in metres (5 mm as in the paper's code).
        max_iterations: most hypotheses; fewer when ``confidence`` is reached (adaptive stopping).
        min_iterations: fewest hypotheses.
        confidence: probability of drawing at least one all-inlier sample.
        max_points: hypotheses are scored on a seeded random subset of at most this many pairs (speed); the
            final inliers and refits use all pairs.
        refine_iterations: refit -> re-classify rounds after the best hypothesis.
        batch_size: hypotheses evaluated at once (vectorised).
        seed: seed of the sampling.

    Returns:
        :class:`RigidFit` with ``T_b_a`` mapping a onto b and the (N,) inlier mask over the input rows.

    Raises:
        TrackingFailed: fewer than 3 finite pairs, or no hypothesis with 3 inliers.
    """
    if threshold <= 0 or not math.isfinite(threshold):
        raise InvalidConfig(f"RANSAC threshold must be a positive number of metres, got {threshold!r}")
    a_all = np.asarray(points_a, dtype=np.float64).reshape(-1, 3)
    b_all = np.asarray(points_b, dtype=np.float64).reshape(-1, 3)
    if a_all.shape != b_all.shape:
        raise TrackingFailed(f"points_a has {a_all.shape[0]} rows but points_b has {b_all.shape[0]}")
    n_total = a_all.shape[0]
    finite = np.all(np.isfinite(a_all), axis=1) & np.all(np.isfinite(b_all), axis=1)
    idx = np.flatnonzero(finite)
    if idx.size < 3:
        raise TrackingFailed(f"a rigid fit needs >= 3 correspondences with valid depth, got {idx.size}")
    a, b = a_all[idx], b_all[idx]
    rng = np.random.default_rng(seed)
    if max_points is not None and a.shape[0] > max_points:
        sub = rng.choice(a.shape[0], size=max_points, replace=False)
        sa, sb = a[sub], b[sub]
    else:
        sa, sb = a, b
    n = sa.shape[0]
    saT, sbT = np.ascontiguousarray(sa.T), np.ascontiguousarray(sb.T)
    th2 = threshold * threshold

    best_cost = np.inf
    best_R, best_t = np.eye(3), np.zeros(3)
    best_count = 0
    done = 0
    needed = float(max_iterations)
    while done < min(needed, max_iterations) or done < min_iterations:
        k = min(batch_size, max_iterations - done) if done < max_iterations else 0
        if k <= 0:
            break
        # Three distinct indices per hypothesis.
        s = np.stack([rng.choice(n, size=3, replace=False) for _ in range(k)]) if n < 64 else _triplets(rng, n, k)
        R, t = _batched_kabsch(sa[s], sb[s])
        # Residuals row by row with broadcasting: no BLAS call (its threading is slow for these thin shapes).
        r2 = np.zeros((k, n))
        for i in range(3):
            d = R[:, i, 0, None] * saT[0] + R[:, i, 1, None] * saT[1] + R[:, i, 2, None] * saT[2]
            d += t[:, i, None] - sbT[i]
            r2 += d * d
        cost = np.minimum(r2, th2).sum(axis=1)  # MSAC: truncated quadratic cost
        j = int(np.argmin(cost))
        if cost[j] < best_cost:
            best_cost = float(cost[j])
            best_R, best_t = R[j], t[j]
            best_count = int(np.count_nonzero(r2[j] < th2))
            w = best_count / n
            if w >= 1.0:
                needed = 0.0
            elif w > 0:
                needed = math.log(1.0 - confidence) / math.log(max(1e-12, 1.0 - w**3))
        done += k
    if best_count < 3:
        raise TrackingFailed(f"RANSAC found no rigid motion with >= 3 inliers within {threshold * 1000:.1f} mm")

    R, t = best_R, best_t
    inl = np.zeros(a.shape[0], dtype=bool)
    for _ in range(max(1, refine_iterations)):
        r2_all = np.sum((np.einsum("ij,nj->ni", R, a) + t - b) ** 2, axis=1)
        new = r2_all < th2
        if new.sum() < 3:
            break
        if np.array_equal(new, inl):
            break
        inl = new
        Rk, tk = _batched_kabsch(a[inl][None], b[inl][None])
        R, t = Rk[0], tk[0]
    r2_all = np.sum((np.einsum("ij,nj->ni", R, a) + t - b) ** 2, axis=1)
    inl = r2_all < th2
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    inliers = np.zeros(n_total, dtype=bool)
    inliers[idx] = inl
    rmse = float(np.sqrt(r2_all[inl].mean())) if inl.any() else float("nan")
    return RigidFit(T_b_a=T, inliers=inliers, rmse=rmse)


def _triplets(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    """(k, 3) random index triplets with distinct entries (resampling the few collisions)."""
    s = rng.integers(0, n, size=(k, 3))
    bad = (s[:, 0] == s[:, 1]) | (s[:, 0] == s[:, 2]) | (s[:, 1] == s[:, 2])
    while bad.any():
        s[bad] = rng.integers(0, n, size=(int(bad.sum()), 3))
        bad = (s[:, 0] == s[:, 1]) | (s[:, 0] == s[:, 2]) | (s[:, 1] == s[:, 2])
    return s


def refine_icp(
    source: np.ndarray,
    target: np.ndarray,
    T_init: np.ndarray,
    *,
    max_distance: float = 0.01,
    iterations: int = 30,
) -> RigidFit:
    """Point-to-point ICP (open3d) of (N, 3) ``source`` onto (M, 3) ``target``, starting at ``T_init``.

    Returns:
        :class:`RigidFit` with ``T_b_a`` mapping source onto target; ``inliers`` marks source points whose
        nearest target point is within ``max_distance`` after the refinement; ``rmse`` is open3d's inlier RMSE.
    """
    import open3d as o3d  # heavy; only when ICP is requested

    src = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    dst = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    src = src[np.all(np.isfinite(src), axis=1)]
    dst = dst[np.all(np.isfinite(dst), axis=1)]
    if src.shape[0] < 3 or dst.shape[0] < 3:
        raise TrackingFailed(f"ICP needs >= 3 points per cloud, got {src.shape[0]} and {dst.shape[0]}")
    pa = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    pb = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst))
    res = o3d.pipelines.registration.registration_icp(
        pa,
        pb,
        max_distance,
        np.asarray(T_init, dtype=np.float64),
        o3d.pipelines.registration.TransformationEstimationPointToPoint(),
        o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=iterations),
    )
    T = np.asarray(res.transformation, dtype=np.float64).copy()
    tree = o3d.geometry.KDTreeFlann(pb)
    moved = transform_points(T, source)
    inl = np.zeros(moved.shape[0], dtype=bool)
    for i, p in enumerate(moved):
        if np.all(np.isfinite(p)):
            _, _, d2 = tree.search_knn_vector_3d(p, 1)
            inl[i] = d2[0] < max_distance**2
    return RigidFit(T_b_a=T, inliers=inl, rmse=float(res.inlier_rmse))
