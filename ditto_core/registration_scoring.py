"""Scoring demo->live hypotheses of :mod:`ditto_core.registration` against the live RGB-D view.

The demo object's model (subsampled lifted points with normals, grey and high-pass values), the geometric
scores of a hypothesis (projected into the live depth: consistent surface, free-space violation, coverage of
the live points), its photometric consistency (NCC of grey and difference-of-Gaussians values), its
agreement with feature matches, and the batched local refinement over shifts and yaws. Vectorised numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ditto_core.camera import lift_depth, project_points
from ditto_core.rigid import rotation_angle, transform_points

if TYPE_CHECKING:
    from ditto_core.registration import RegistrationConfig
    from ditto_core.registration_views import TableView

__all__: list[str] = []  # internal to ditto_core.registration


def _to_plane(view: TableView, p: np.ndarray) -> np.ndarray:
    return np.einsum("ji,nj->ni", view.E, p - view.origin)


def _hs_hist(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    return _hs_hist_hsv(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2HSV), mask)


def _hs_hist_hsv(hsv: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(144,) normalised hue/saturation histogram (18 x 8 bins) of the (H, W, 3) uint8 HSV image inside mask."""
    h = cv2.calcHist([hsv], [0, 1], mask.astype(np.uint8), [18, 8], [0, 180, 0, 256]).ravel()
    return h / max(float(h.sum()), 1e-9)


def _normals(points: np.ndarray, toward: np.ndarray) -> np.ndarray:
    """(N, 3) unit normals (open3d, 12 neighbours), oriented toward the point ``toward``."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(12))
    n = np.asarray(pc.normals)
    flip = np.einsum("ni,ni->n", n, toward - points) < 0
    n[flip] *= -1
    return n


def _rz(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros((*np.shape(theta), 3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


@dataclass(frozen=True)
class _Model:
    """The demo object: subsampled points (camera a and plane frame), front normals, pixels, grey values."""

    cam: np.ndarray
    plane: np.ndarray
    normals: np.ndarray
    plane_normals: np.ndarray
    gray: np.ndarray
    highpass: np.ndarray
    hist: np.ndarray
    height: float
    radius: float


def _model(view: TableView, mask: np.ndarray, cfg: RegistrationConfig, rng: np.random.Generator) -> _Model | None:
    """The demo object's model, or None with fewer than 10 valid-depth pixels in the mask."""
    m = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if m.sum() < 30:
        m = mask.astype(bool)
    pts, uv = lift_depth(view.depth, view.K, m)
    if pts.shape[0] < 10:
        return None
    q = _to_plane(view, pts)
    keep = q[:, 2] > cfg.table_clearance
    if keep.sum() >= 30:
        pts, uv, q = pts[keep], uv[keep], q[keep]
    # a random subset in random order, so that every prefix (the ICP's points) is a random subset too
    if pts.shape[0] > cfg.max_source_points:
        sel = rng.choice(pts.shape[0], cfg.max_source_points, replace=False)
    else:
        sel = rng.permutation(pts.shape[0])
    pts, uv, q = pts[sel], uv[sel], q[sel]
    n = _normals(pts, np.zeros(3)) if pts.shape[0] >= 12 else -pts / np.linalg.norm(pts, axis=1, keepdims=True)
    centre = np.median(q[:, :2], axis=0)
    radius = float(np.percentile(np.linalg.norm(q[:, :2] - centre, axis=1), 95))
    return _Model(
        pts, q, n, np.einsum("ji,nj->ni", view.E, n), view.gray[uv[:, 1], uv[:, 0]], view.highpass[uv[:, 1], uv[:, 0]],
        _hs_hist(view.rgb, mask), float(np.percentile(q[:, 2], 98)), radius,
    )  # fmt: skip


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape[0] < 8:
        return 0.0
    a, b = a - a.mean(), b - b.mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / den) if den > 1e-6 else 0.0


@dataclass(frozen=True)
class _Scored:
    T: np.ndarray
    fitness: float
    violation: float
    coverage: float
    photometric: float
    features: int
    score: float
    inliers: np.ndarray
    rmse: float
    box: list[int] | None
    rotation: float
    place: np.ndarray
    yaw: float
    shift: np.ndarray = field(default_factory=lambda: np.zeros(2))
    candidate: int = -1


def _score(
    model: _Model, demo: TableView, live: TableView, T: np.ndarray, yaw: float, target: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray] | None, cfg: RegistrationConfig,
) -> _Scored:  # fmt: skip
    from scipy.spatial import cKDTree

    p = transform_points(T, model.cam)
    n = np.einsum("ij,nj->ni", T[:3, :3], model.normals)
    uv = project_points(p, live.K)
    h, w = live.depth.shape
    with np.errstate(invalid="ignore"):
        inside = np.all(np.isfinite(uv), axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1)
        inside &= (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    ui = np.zeros(p.shape[0], np.int64)
    vi = np.zeros(p.shape[0], np.int64)
    ui[inside], vi[inside] = np.rint(uv[inside, 0]), np.rint(uv[inside, 1])
    z = np.where(inside, live.depth[vi, ui], np.nan)
    front = inside & np.isfinite(z) & (np.einsum("ni,ni->n", n, -p) > 0)
    tol = cfg.consistency + cfg.consistency_z2 * p[:, 2] ** 2
    dz = p[:, 2] - z
    with np.errstate(invalid="ignore"):
        cons = front & (np.abs(dz) < tol)
        viol = front & (dz < -tol)
    nf = max(int(front.sum()), 1)
    fitness, violation = float(cons.sum()) / nf, float(viol.sum()) / nf
    photometric = 0.0
    if cons.sum() >= 8:
        g = live.gray[vi[cons], ui[cons]]
        hp = live.highpass[vi[cons], ui[cons]]
        photometric = 0.5 * (_ncc(model.gray[cons], g) + _ncc(model.highpass[cons], hp))
    coverage = 0.0
    if target.shape[0]:
        d, _ = cKDTree(p).query(target, k=1, distance_upper_bound=0.01)
        coverage = float(np.isfinite(d).mean())
    feats = 0
    if pairs is not None and pairs[0].shape[0]:
        feats = int((np.linalg.norm(transform_points(T, pairs[0]) - pairs[1], axis=1) < 0.01).sum())
    score = (
        fitness - cfg.violation_weight * violation + cfg.coverage_weight * coverage
        + cfg.photometric_weight * photometric + cfg.feature_weight * min(1.0, feats / 12.0)
    )  # fmt: skip
    box = None
    if cons.any():
        box = [int(np.floor(uv[cons, 0].min())), int(np.floor(uv[cons, 1].min())),
               int(np.ceil(uv[cons, 0].max())) + 1, int(np.ceil(uv[cons, 1].max())) + 1]  # fmt: skip
    rmse = float(np.sqrt(np.mean(dz[cons] ** 2))) if cons.any() else float("nan")
    place = transform_points(T, model.cam.mean(axis=0, keepdims=True))[0]
    return _Scored(T, fitness, violation, coverage, photometric, feats, float(score), cons, rmse, box,
                   rotation_angle(T), place, yaw)  # fmt: skip


def _ncc_rows(a: np.ndarray, b: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(H,) NCC per row of the (N,) model values a and (H, N) values b over the (H, N) bool mask m, float64,
    mean-centred per row as :func:`_ncc` (0 with fewer than 8 points or no variance)."""
    cnt = m.sum(1)
    c = np.maximum(cnt, 1)
    ma, mb = (a[None] * m).sum(1) / c, (b * m).sum(1) / c
    da, db = (a[None] - ma[:, None]) * m, (b - mb[:, None]) * m
    den = np.sqrt((da * da).sum(1) * (db * db).sum(1))
    return np.where((cnt >= 8) & (den > 1e-6), (da * db).sum(1) / np.maximum(den, 1e-9), 0.0)


def _score_batch(
    model: _Model, live: TableView, Ts: np.ndarray, yaws: np.ndarray, target: np.ndarray,
    pairs: tuple[np.ndarray, np.ndarray] | None, cfg: RegistrationConfig,
) -> list[_Scored]:  # fmt: skip
    """:func:`_score` of H hypotheses ``Ts`` (H, 4, 4) at once: the projections as (H, N) arrays, the coverage
    from a KD-tree of each hypothesis' moved points (as :func:`_score`)."""
    from scipy.spatial import cKDTree

    H = Ts.shape[0]
    R, t = Ts[:, :3, :3], Ts[:, :3, 3]
    p = np.einsum("hij,nj->hni", R, model.cam) + t[:, None]  # (H, N, 3)
    n = np.einsum("hij,nj->hni", R, model.normals)
    h, w = live.depth.shape
    K = live.K
    with np.errstate(invalid="ignore", divide="ignore"):
        z_pos = np.where(p[..., 2] > 0, p[..., 2], np.nan)
        u = K.fx * p[..., 0] / z_pos + K.cx
        v = K.fy * p[..., 1] / z_pos + K.cy
        inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    ui = np.where(inside, np.rint(np.where(inside, u, 0.0)), 0).astype(np.int64)
    vi = np.where(inside, np.rint(np.where(inside, v, 0.0)), 0).astype(np.int64)
    z = np.where(inside, live.depth[vi, ui], np.nan)
    front = inside & np.isfinite(z) & (np.einsum("hni,hni->hn", n, -p) > 0)
    tol = cfg.consistency + cfg.consistency_z2 * p[..., 2] ** 2
    dz = p[..., 2] - z
    with np.errstate(invalid="ignore"):
        cons = front & (np.abs(dz) < tol)
        viol = front & (dz < -tol)
    nf = np.maximum(front.sum(1), 1)
    fitness, violation = cons.sum(1) / nf, viol.sum(1) / nf
    photo = 0.5 * (
        _ncc_rows(model.gray.astype(np.float64), live.gray[vi, ui].astype(np.float64), cons)
        + _ncc_rows(model.highpass.astype(np.float64), live.highpass[vi, ui].astype(np.float64), cons)
    )
    photo = np.where(cons.sum(1) >= 8, photo, 0.0)
    coverage = np.zeros(H)
    if target.shape[0]:
        # one small KD-tree per hypothesis (N points) is faster than one over all H N points with a 4th
        # coordinate per hypothesis (the same distances: that coordinate's difference is 0 within a hypothesis)
        for i in range(H):
            d, _ = cKDTree(p[i]).query(target, k=1, distance_upper_bound=0.01)
            coverage[i] = np.isfinite(d).mean()
    feats = np.zeros(H, dtype=np.int64)
    if pairs is not None and pairs[0].shape[0]:
        moved = np.einsum("hij,nj->hni", R, pairs[0]) + t[:, None]
        feats = (np.linalg.norm(moved - pairs[1][None], axis=2) < 0.01).sum(1)
    score = (
        fitness - cfg.violation_weight * violation + cfg.coverage_weight * coverage
        + cfg.photometric_weight * photo + cfg.feature_weight * np.minimum(1.0, feats / 12.0)
    )  # fmt: skip
    centre = model.cam.mean(axis=0)
    out = []
    for i in range(H):
        c = cons[i]
        box = None
        if c.any():
            box = [int(np.floor(u[i, c].min())), int(np.floor(v[i, c].min())),
                   int(np.ceil(u[i, c].max())) + 1, int(np.ceil(v[i, c].max())) + 1]  # fmt: skip
        rmse = float(np.sqrt(np.mean(dz[i, c] ** 2))) if c.any() else float("nan")
        out.append(_Scored(Ts[i], float(fitness[i]), float(violation[i]), float(coverage[i]), float(photo[i]),
                           int(feats[i]), float(score[i]), c, rmse, box, rotation_angle(Ts[i]),
                           R[i] @ centre + t[i], float(yaws[i])))  # fmt: skip
    return out


def _distinct(a: _Scored, b: _Scored) -> bool:
    """Two hypotheses at different places (> 2 cm) or yaws (> 30 deg)."""
    dyaw = abs((a.yaw - b.yaw + np.pi) % (2 * np.pi) - np.pi)
    return bool(np.linalg.norm(a.place - b.place) > 0.02 or dyaw > np.radians(30))


def _masked_ncc(a: np.ndarray, b: np.ndarray, m: np.ndarray) -> np.ndarray:
    """(B,) NCC of the (N,) model values a and the (B, N) values b over the (B, N) 0/1 float32 mask m (0 with
    fewer than 8 points), from masked sums: cov = S_ab - S_a S_b / n, var_a = S_aa - S_a^2 / n, ... Both are
    centred on a's mean first, so the float32 sums do not cancel."""
    c = np.float32(a.mean())
    a = (a - c).astype(np.float32)
    mb = m * (b - c)
    cnt = m.sum(1)
    n = np.maximum(cnt, 1.0)
    s_a, s_aa = (m * a).sum(1), (m * (a * a)).sum(1)
    s_b, s_bb, s_ab = mb.sum(1), (mb * mb).sum(1), (mb * a).sum(1)
    cov = s_ab - s_a * s_b / n
    den = np.sqrt(np.maximum(s_aa - s_a * s_a / n, 0.0) * np.maximum(s_bb - s_b * s_b / n, 0.0))
    return np.where((cnt >= 8) & (den > 1e-6), cov / np.maximum(den, 1e-9), 0.0)


def _photo_refine(
    model: _Model, demo: TableView, live: TableView, yaw: float, shift: np.ndarray, src_c: np.ndarray,
    step: float, cfg: RegistrationConfig,
) -> tuple[float, np.ndarray]:  # fmt: skip
    """The best (yaw, shift) of a (2k+1)^2 x 7 grid of shifts (``step`` m) and yaws (about the object's
    centre) around the given one, by fitness - violation_weight * violation + photometric_weight * NCC.

    Every grid point b moves the plane-frame model by ``q = Rz(yaw_b) P + (shift_b, 0)``, i.e. the live camera
    sees ``p = M_b P + t_b`` with ``M_b = E Rz(yaw_b)``, ``t_b = E (shift_b, 0) + origin``; all (B, N) arrays
    are float32 (B = 7 (2k+1)^2 grid points, N model points), the NCC sums float64."""
    k = cfg.refine_grid
    g = np.arange(-k, k + 1) * step
    dyaw = np.arange(-3, 4) * 0.02 * (step / cfg.refine_shift)
    dx, dy, dt = (a.ravel() for a in np.meshgrid(g, g, dyaw, indexing="ij"))
    ys = yaw + dt
    cen = _rz(np.asarray(yaw))[:2, :2] @ src_c + shift  # rotate about the object's centre
    c, s = np.cos(ys), np.sin(ys)
    shifts = np.stack([cen[0] - (c * src_c[0] - s * src_c[1]) + dx, cen[1] - (s * src_c[0] + c * src_c[1]) + dy], 1)
    E, o = live.E, live.origin
    M = np.einsum("ij,bjk->bik", E, _rz(ys))  # (B, 3, 3)
    t = shifts @ E[:, :2].T + o  # (B, 3)
    P = model.plane.astype(np.float32)
    PT = np.ascontiguousarray(P.T)  # (3, N): contiguous coordinate rows (the same values, faster broadcasting)
    Mf, tf = M.astype(np.float32), t.astype(np.float32)
    # camera coordinates (B, N) by broadcasting (a BLAS product of these shapes is slow with several threads)
    px, py, pz = (
        Mf[:, i, 0:1] * PT[None, 0] + Mf[:, i, 1:2] * PT[None, 1] + (Mf[:, i, 2:3] * PT[None, 2] + tf[:, i : i + 1])
        for i in range(3)
    )
    # facing the live camera: n_cam . (-p) = -(N . P + N . M^T t) (rotations keep dot products)
    Nrm = model.plane_normals.astype(np.float32)
    NT = np.ascontiguousarray(Nrm.T)
    Mt = np.einsum("bji,bj->bi", Mf, tf)
    facing = (Nrm * P).sum(1)[None] + sum(Mt[:, i : i + 1] * NT[None, i] for i in range(3))
    facing = -facing
    K = live.K
    h, w = live.depth.shape
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.float32(1.0) / pz
        u = np.float32(K.fx) * px * inv + np.float32(K.cx)
        v = np.float32(K.fy) * py * inv + np.float32(K.cy)
        inside = (pz > 0) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    flat = np.where(inside, np.rint(v).astype(np.int64) * w + np.rint(u).astype(np.int64), 0)
    dep, gray, hp = live.lookup_planes  # (H W,) each: contiguous gathers and (B, N) results
    z = dep[flat]
    front = inside & np.isfinite(z) & (facing > 0)
    tol = np.float32(cfg.consistency) + np.float32(cfg.consistency_z2) * pz * pz
    with np.errstate(invalid="ignore"):
        dz = pz - z
        cons = front & (np.abs(dz) < tol)
        viol = front & (dz < -tol)
    nf = np.maximum(front.sum(1), 1)
    m = cons.astype(np.float32)
    photo = 0.5 * (_masked_ncc(model.gray, gray[flat], m) + _masked_ncc(model.highpass, hp[flat], m))
    obj = cons.sum(1) / nf - cfg.violation_weight * viol.sum(1) / nf + cfg.photometric_weight * photo
    i = int(np.argmax(obj))
    return float(ys[i]), shifts[i]
