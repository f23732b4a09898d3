"""Table plane and the objects standing on it, from one depth image (paper Sec. III-A, without SAM).

The table is the dominant plane of the depth image (RANSAC: seeded numpy + least squares for the
segmentation, deterministic); what stands more than ``min_height`` above it is split into segments
by connected components in image space, cut at depth discontinuities, so two touching objects at
different depths stay apart. These segments play the role of SAM's "segment everything" masks in
the paper's appendix heuristic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ditto_core.camera import Intrinsics, lift_depth, valid_depth
from ditto_core.errors import InvalidConfig, SegmentationFailed

__all__ = [
    "TabletopConfig",
    "Plane",
    "Segment",
    "Tabletop",
    "fit_table_plane",
    "ransac_plane",
    "plane_heights",
    "segment_tabletop",
]


@dataclass(frozen=True)
class TabletopConfig:
    """Options of the table-plane fit and the clustering above it."""

    plane_threshold: float = 0.008  # m, RANSAC inlier distance of the table plane
    plane_iterations: int = 300  # RANSAC hypotheses of the plane fit
    plane_stride: int = 4  # lift every n-th pixel for the plane fit (speed)
    min_height: float = 0.012  # m, a point this far above the plane belongs to an object
    height_noise: float = 0.01  # m per m^2 of depth: the threshold grows with depth^2 (stereo/ToF noise)
    max_height: float = 0.6  # m, higher points (people, shelves) are not tabletop objects
    depth_edge: float = 0.015  # m per m of depth: neighbours differing more are cut apart
    min_area: float = 2.5e-4  # fraction of the image: smaller segments are noise
    max_depth: float = 3.0  # m, ignore anything farther
    max_extent: float = 0.6  # m, larger segments are walls or furniture, not tabletop objects
    fill_holes: bool = True  # a tray's or box's floor enclosed by its rim belongs to it (as SAM would say)
    floor_height: float = 0.004  # m: inside a segment's convex hull, pixels this high are its floor
    seed: int = 0  # RANSAC seed
    # "numpy": seeded RANSAC + least squares, the same plane every run (the segmentation's); "open3d": open3d's
    # parallel segment_plane, which returns one of nearly equal planes run to run despite the seed (the
    # robot's perception keeps it; the registration's RegistrationConfig.tabletop uses "numpy")
    plane_fit: str = "open3d"


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . p + offset = 0`` in the camera frame; the normal points towards the camera.

    Attributes:
        normal: (3,) float64 unit normal, camera frame.
        offset: metres; the camera origin is at height ``offset`` > 0 above the plane.
        inlier_ratio: fraction of the fitted points within the RANSAC threshold.
    """

    normal: np.ndarray
    offset: float
    inlier_ratio: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed height in metres of (N, 3) camera-frame points above the plane."""
        return np.asarray(points, dtype=np.float64).reshape(-1, 3) @ self.normal + self.offset


@dataclass(frozen=True)
class Segment:
    """One connected region standing on the table.

    Attributes:
        label: its label in :attr:`Tabletop.labels` (>= 1).
        mask: (H, W) bool pixels of the segment.
        centroid: (3,) float64 metres, camera frame, of its valid-depth points.
        extent: (3,) float64 metres, robust size (2nd-98th percentile) along the camera axes.
        area: number of pixels.
    """

    label: int
    mask: np.ndarray
    centroid: np.ndarray
    extent: np.ndarray
    area: int

    @property
    def size(self) -> float:
        """Largest robust extent in metres."""
        return float(np.max(self.extent))


@dataclass(frozen=True)
class Tabletop:
    """Result of :func:`segment_tabletop`.

    Attributes:
        plane: the table plane.
        heights: (H, W) float32 metres above the plane (NaN where depth is invalid).
        above: (H, W) bool pixels above the plane (before the area filter).
        labels: (H, W) int32 segment labels, 0 = table/background.
        segments: segments sorted by decreasing area.
    """

    plane: Plane
    heights: np.ndarray
    above: np.ndarray
    labels: np.ndarray
    segments: list[Segment] = field(default_factory=list)

    def segment_at(self, u: float, v: float, *, radius: int = 15) -> Segment | None:
        """The segment under pixel (u, v), or the nearest one within ``radius`` pixels."""
        h, w = self.labels.shape
        ui, vi = int(round(u)), int(round(v))
        if not (0 <= ui < w and 0 <= vi < h):
            return None
        lab = int(self.labels[vi, ui])
        if lab == 0:
            y0, y1, x0, x1 = max(vi - radius, 0), min(vi + radius + 1, h), max(ui - radius, 0), min(ui + radius + 1, w)
            win = self.labels[y0:y1, x0:x1]
            ys, xs = np.nonzero(win)
            if ys.size == 0:
                return None
            k = int(np.argmin((ys + y0 - vi) ** 2 + (xs + x0 - ui) ** 2))
            lab = int(win[ys[k], xs[k]])
        for s in self.segments:
            if s.label == lab:
                return s
        return None


def fit_table_plane(depth: np.ndarray, K: Intrinsics, config: TabletopConfig | None = None) -> Plane:
    """Fit the dominant plane of a depth image by RANSAC (``config.plane_fit``).

    ``"numpy"`` (the segmentation's): seeded RANSAC then least squares on its inliers, deterministic for a
    ``config.seed``; open3d's parallel ``segment_plane`` (``"open3d"``) returns one of two planes run to
    run despite its seed, and every segmentation mask downstream moved with it.

    Args:
        depth: (H, W) float depth in metres (NaN/0 invalid).
        K: intrinsics of the image.

    Raises:
        SegmentationFailed: fewer than 100 valid depth pixels or no plane found.
    """
    cfg = config or TabletopConfig()
    s = max(int(cfg.plane_stride), 1)
    d = np.asarray(depth, dtype=np.float32)
    sub = np.full_like(d, np.nan)
    sub[::s, ::s] = d[::s, ::s]
    sub[~(valid_depth(sub) & (sub < cfg.max_depth))] = np.nan
    pts, _ = lift_depth(sub, K)
    if pts.shape[0] < 100:
        raise SegmentationFailed(f"table plane: only {pts.shape[0]} valid depth pixels, need at least 100")
    if cfg.plane_fit == "numpy":
        n, off, inl = ransac_plane(pts, cfg.plane_threshold, cfg.plane_iterations, np.random.default_rng(cfg.seed))
    elif cfg.plane_fit == "open3d":
        n, off, inl = _open3d_plane(pts, cfg)
    else:
        raise InvalidConfig(f"unknown plane_fit {cfg.plane_fit!r}; valid options are numpy, open3d")
    if off < 0:  # orient so that the camera (origin) is above the plane
        n, off = -n, -off
    return Plane(normal=n, offset=off, inlier_ratio=float(inl.mean()))


def _open3d_plane(pts: np.ndarray, cfg: TabletopConfig) -> tuple[np.ndarray, float, np.ndarray]:
    import open3d as o3d

    o3d.utility.random.seed(int(cfg.seed))
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    model, inliers = pc.segment_plane(
        distance_threshold=float(cfg.plane_threshold), ransac_n=3, num_iterations=int(cfg.plane_iterations)
    )
    n = np.array([float(x) for x in model[:3]], dtype=np.float64)
    norm = float(np.linalg.norm(n))
    if not np.isfinite(norm) or norm < 1e-9:
        raise SegmentationFailed("table plane: RANSAC returned a degenerate plane")
    inl = np.zeros(pts.shape[0], dtype=bool)
    inl[np.asarray(inliers, dtype=np.int64)] = True
    return n / norm, float(model[3]) / norm, inl


def _plane_lsq(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane of (N, 3) points: (unit normal (3,), offset) with normal . p + offset = 0."""
    c = p.mean(axis=0)
    _, _, Vt = np.linalg.svd(p - c, full_matrices=False)
    nrm = Vt[2]
    return nrm, float(-nrm @ c)


def ransac_plane(
    pts: np.ndarray, threshold: float, iterations: int, rng: np.random.Generator, *, batch: int = 50
) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC plane of (N, 3) points (metres): (unit normal (3,), offset, inlier mask (N,) bool).

    ``iterations`` 3-point hypotheses (scored in batches by their inlier count within ``threshold``),
    the best one refitted twice by least squares on its inliers. Same ``rng`` state, same plane.

    Raises:
        SegmentationFailed: every hypothesis was degenerate (collinear samples).
    """
    p = np.asarray(pts, dtype=np.float64)
    best_n, best_off, best_count = None, 0.0, -1
    for start in range(0, max(int(iterations), 1), batch):
        k = min(batch, int(iterations) - start) if iterations > 0 else 1
        idx = rng.integers(0, p.shape[0], size=(k, 3))
        a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
        nrm = np.cross(b - a, c - a)
        norm = np.linalg.norm(nrm, axis=1)
        ok = norm > 1e-12
        if not ok.any():
            continue
        nrm, a = nrm[ok] / norm[ok, None], a[ok]
        off = -np.einsum("ij,ij->i", nrm, a)
        counts = (np.abs(p @ nrm.T + off) < threshold).sum(axis=0)
        j = int(np.argmax(counts))  # first of the best: ties resolve the same way every run
        if counts[j] > best_count:
            best_n, best_off, best_count = nrm[j], float(off[j]), int(counts[j])
    if best_n is None:
        raise SegmentationFailed("table plane: RANSAC returned a degenerate plane")
    n, off = best_n, best_off
    inl = np.abs(p @ n + off) < threshold
    for _ in range(2):
        if inl.sum() < 3:
            break
        n, off = _plane_lsq(p[inl])
        inl = np.abs(p @ n + off) < threshold
    return n, off, inl


def plane_heights(depth: np.ndarray, K: Intrinsics, plane: Plane) -> np.ndarray:
    """(H, W) float32 height in metres of every pixel's 3D point above ``plane`` (NaN if invalid)."""
    d = np.asarray(depth, dtype=np.float64)
    h, w = d.shape
    u = (np.arange(w, dtype=np.float64) - K.cx) / K.fx
    v = (np.arange(h, dtype=np.float64) - K.cy) / K.fy
    n = plane.normal
    ray_dot = n[0] * u[None, :] + n[1] * v[:, None] + n[2]
    out = d * ray_dot + plane.offset
    out[~valid_depth(d)] = np.nan
    return out.astype(np.float32)


def depth_edges(depth: np.ndarray, rel: float) -> np.ndarray:
    """(H, W) bool pixels whose depth differs from a 4-neighbour by more than ``rel * depth``."""
    d = np.where(valid_depth(depth), depth, np.nan).astype(np.float32)
    edge = np.zeros(d.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        dy = np.abs(np.diff(d, axis=0)) > rel * np.fmin(d[1:], d[:-1])
        dx = np.abs(np.diff(d, axis=1)) > rel * np.fmin(d[:, 1:], d[:, :-1])
    edge[1:] |= dy
    edge[:-1] |= dy
    edge[:, 1:] |= dx
    edge[:, :-1] |= dx
    return edge


def components(mask: np.ndarray, depth: np.ndarray, rel_edge: float, min_area: int) -> np.ndarray:
    """Label the connected components of ``mask`` cut at depth edges; (H, W) int32, 0 = none.

    Edge pixels are given back to the neighbouring component afterwards, so masks keep their outline.
    """
    m = np.asarray(mask, dtype=bool)
    core = m & ~depth_edges(depth, rel_edge)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(core.astype(np.uint8), connectivity=4)
    keep = np.zeros(n, dtype=np.int32)
    nxt = 1
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] >= min_area:
            keep[i] = nxt
            nxt += 1
    lab = keep[lab]
    # hand the cut edge pixels back to an adjacent component (two dilation rounds)
    for _ in range(2):
        rest = m & (lab == 0)
        if not rest.any():
            break
        grown = cv2.dilate(lab.astype(np.float32), np.ones((3, 3), np.uint8)).astype(np.int32)
        lab = np.where(rest, grown, lab)
    return lab.astype(np.int32)


def segment_tabletop(
    depth: np.ndarray,
    K: Intrinsics,
    config: TabletopConfig | None = None,
    *,
    plane: Plane | None = None,
    exclude: np.ndarray | None = None,
) -> Tabletop:
    """Find the table plane (unless given) and the segments standing on it.

    Args:
        depth: (H, W) float depth in metres.
        K: intrinsics.
        plane: reuse a plane fitted before (a static camera keeps its table).
        exclude: optional (H, W) bool pixels never part of a segment (e.g. the hand).

    Returns:
        A :class:`Tabletop` with segments sorted by decreasing pixel area.
    """
    cfg = config or TabletopConfig()
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3:
        d = d[..., 0]
    pl = plane if plane is not None else fit_table_plane(d, K, cfg)
    heights = plane_heights(d, K, pl)
    with np.errstate(invalid="ignore"):
        thr = cfg.min_height + cfg.height_noise * d.astype(np.float64) ** 2
        above = (heights > thr) & (heights < cfg.max_height) & (d < cfg.max_depth)
    if exclude is not None:
        above &= ~np.asarray(exclude, dtype=bool)
    min_area = max(int(cfg.min_area * d.size), 20)
    labels = components(above, d, cfg.depth_edge, min_area)
    if cfg.fill_holes:
        labels = fill_label_holes(labels, exclude, heights=heights, floor_height=cfg.floor_height)
    segs = [s for s in segments_from_labels(labels, d, K) if s.size <= cfg.max_extent]
    if len(segs) < int(labels.max()):
        keep = np.zeros(int(labels.max()) + 1, dtype=bool)
        keep[[s.label for s in segs]] = True
        labels = np.where(keep[labels], labels, 0).astype(np.int32)
    return Tabletop(plane=pl, heights=heights, above=above, labels=labels, segments=segs)


def fill_label_holes(
    labels: np.ndarray,
    exclude: np.ndarray | None = None,
    *,
    heights: np.ndarray | None = None,
    floor_height: float = 0.004,
) -> np.ndarray:
    """Give each segment the raised, unlabelled pixels inside its convex hull (a tray's or box's floor).

    A container's floor is lower than ``min_height`` but still ``floor_height`` above the table, and
    its rim alone would be a poor mask (SAM would segment the whole tray). Only pixels inside the
    segment's convex hull that stand at least ``floor_height`` above the table (``heights``, (H, W)
    metres) are added, so the table seen through a ring or a mug's handle stays out; ``exclude``
    pixels (hand, manipulated object) never are.
    """
    out = labels.copy()
    if heights is None:
        return out
    h, w = labels.shape
    free = labels == 0
    if exclude is not None:
        free &= ~np.asarray(exclude, dtype=bool)
    with np.errstate(invalid="ignore"):
        raised = free & (heights > floor_height)
    raised = cv2.morphologyEx(raised.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    for lab in range(1, int(labels.max()) + 1):
        ys, xs = np.nonzero(labels == lab)
        if ys.size < 3:
            continue
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        hull = np.zeros((y1 - y0, x1 - x0), np.uint8)
        pts = np.stack([xs - x0, ys - y0], axis=1).astype(np.int32)
        cv2.fillConvexPoly(hull, cv2.convexHull(pts), 1)
        floor = hull.astype(bool) & raised[y0:y1, x0:x1] & (out[y0:y1, x0:x1] == 0)
        out[y0:y1, x0:x1][floor] = lab
    return out


def segments_from_labels(labels: np.ndarray, depth: np.ndarray, K: Intrinsics) -> list[Segment]:
    """Build :class:`Segment` objects for every label >= 1, sorted by decreasing area."""
    segs: list[Segment] = []
    n = int(labels.max()) if labels.size else 0
    for lab in range(1, n + 1):
        m = labels == lab
        area = int(m.sum())
        if area == 0:
            continue
        pts, _ = lift_depth(depth, K, m)
        if pts.shape[0] >= 3:
            lo, hi = np.percentile(pts, [2, 98], axis=0)
            centroid, extent = np.median(pts, axis=0), hi - lo
        else:
            centroid, extent = np.full(3, np.nan), np.zeros(3)
        segs.append(Segment(label=lab, mask=m, centroid=centroid, extent=extent, area=area))
    segs.sort(key=lambda s: -s.area)
    return segs
