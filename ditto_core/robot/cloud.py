"""Point-cloud helpers of the grasp sampler: voxel downsampling, normals, and the free space a depth image shows.

Frames: the points' frame throughout (the arm base for the sampler), metres.
"""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics

__all__ = ["voxel_downsample", "estimate_normals", "FreeSpace", "mass_centre_estimate"]


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """(N, 3) -> (M, 3): the first point of every ``voxel``-sized cell (deterministic)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) == 0:
        return p
    k = np.floor(p / voxel).astype(np.int64)
    k -= k.min(axis=0)
    span = k.max(axis=0) + 1
    keys = (k[:, 0] * span[1] + k[:, 1]) * span[2] + k[:, 2]  # one integer per cell: 1-D unique is fast
    _, idx = np.unique(keys, return_index=True)
    return p[np.sort(idx)]


def mass_centre_estimate(points: np.ndarray, *, percentile: float = 2.0, angle_steps: int = 45) -> np.ndarray:
    """(3,) the mass centre of an object from its (N, 3) single-view cloud (+z up, metres), for a uniform solid.

    The cloud's mean leans towards the faces the camera sees; an object standing on the table is seen from above,
    so its top covers its whole footprint: the centre is the middle of the footprint's smallest-area bounding
    rectangle (extents from the ``percentile`` to the 100 - ``percentile`` percentile, over ``angle_steps``
    orientations in 90 deg), at the middle of the cloud's height range.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) == 0:
        return np.full(3, np.nan)
    xy = p[:, :2] - p[:, :2].mean(axis=0)
    best: tuple[float, np.ndarray] | None = None
    for a in np.linspace(0.0, np.pi / 2, angle_steps, endpoint=False):
        axes = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        lo, hi = np.percentile(xy @ axes.T, [percentile, 100 - percentile], axis=0)
        area = float(np.prod(hi - lo))
        if best is None or area < best[0]:
            best = (area, (0.5 * (lo + hi)) @ axes)
    assert best is not None
    c = p[:, :2].mean(axis=0) + best[1]
    zlo, zhi = np.percentile(p[:, 2], [percentile, 100 - percentile])
    return np.array([c[0], c[1], 0.5 * (zlo + zhi)])


def estimate_normals(points: np.ndarray, viewpoint: np.ndarray, *, k: int = 16) -> np.ndarray:
    """(N, 3) unit normals of (N, 3) points by local PCA (open3d), flipped towards ``viewpoint`` (3,)."""
    import open3d as o3d

    p = np.asarray(points, dtype=np.float64)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=k))
    n = np.asarray(pc.normals)
    flip = np.einsum("ij,ij->i", n, np.asarray(viewpoint)[None] - p) < 0
    n[flip] *= -1
    return n


class FreeSpace:
    """What one depth image says about free space: a point is *hidden* when it lies more than ``margin``
    behind the observed surface along its camera ray (it may be inside an object). Points outside the
    image or where depth is invalid count as free (nothing was seen there).

    ``depth`` (H, W) float metres, ``K`` intrinsics, ``T_frame_cam`` (4, 4) camera pose in the frame of the
    query points.
    """

    def __init__(self, depth: np.ndarray, K: Intrinsics, T_frame_cam: np.ndarray, *, margin: float = 0.015) -> None:
        self.depth = np.asarray(depth, dtype=np.float64)
        self.K = K
        self.T_cam_frame = np.linalg.inv(np.asarray(T_frame_cam, dtype=np.float64))
        self.margin = float(margin)

    def hidden(self, points: np.ndarray, margin: float | None = None) -> np.ndarray:
        """(N,) bool for (N, 3) points in the query frame (``margin`` overrides the instance's, metres)."""
        p = np.asarray(points, dtype=np.float64) @ self.T_cam_frame[:3, :3].T + self.T_cam_frame[:3, 3]
        K = self.K
        h, w = self.depth.shape
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u: np.ndarray = np.round(K.fx * p[:, 0] / z + K.cx)
            v: np.ndarray = np.round(K.fy * p[:, 1] / z + K.cy)
        inside = (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        out = np.zeros(len(p), dtype=bool)
        idx = np.nonzero(inside)[0]
        d = self.depth[v[idx].astype(int), u[idx].astype(int)]
        out[idx] = np.isfinite(d) & (z[idx] > d + (self.margin if margin is None else margin))
        return out

    def hidden_fraction(self, points: np.ndarray) -> float:
        return float(self.hidden(points).mean()) if len(points) else 0.0
