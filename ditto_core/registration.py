"""Demo->live registration of one object on the table, without relying on many feature matches.

Between a demonstration and a live view, an object standing on a table moves mainly by a translation on the
table plane and a rotation about its normal (the *tabletop prior*). With the table plane fitted in both views
(:mod:`ditto_core.segment.tabletop`), the demo->live transform has three free parameters (in-plane shift, yaw):

1. **Candidates**: the segments standing on the live table (``segment_tabletop``), ranked by appearance (the
   Bhattacharyya coefficient of hue/saturation histograms, demo mask vs segment) and size (height above the
   table, horizontal extent); plus the places that hypotheses from a feature matcher point to.
2. **Hypotheses**: per candidate, ``yaw_hypotheses`` yaws about the plane normal (and each seed transform,
   e.g. the matcher's RANSAC fit, projected onto the prior), refined together by a batched 3-DoF
   point-to-plane ICP (vectorised; live normals from open3d) of the demo object's lifted cloud onto the live
   points above the table near the candidate.
3. **Scores**: *geometric* -- projecting the moved demo points into the live depth image: the fraction that
   lands on the observed surface (``fitness``), the fraction that would float in observed free space
   (``violation``), and the fraction of the candidate's live points explained (``coverage``); *photometric*
   -- normalised cross-correlation of the demo's and the live image's grey values and high-pass
   (difference-of-Gaussians) values at the consistent points, which resolves the yaw of a textured
   symmetric object (a can's label); *features* -- matcher correspondences the hypothesis agrees with.
   Hypotheses scoring within ``ambiguity`` of the best are tied (a symmetric, untextured object): the
   smallest rotation wins and the result says it was ambiguous.

The scoring and the local refinement live in :mod:`ditto_core.registration_scoring`. The caller
(:mod:`ditto_core.warp`) decides from ``fitness``/``violation``/``coverage`` (``accepted``)
whether the result is convincing; nothing is returned silently as a guess.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ditto_core.registration_scoring import (
    _distinct,
    _Model,
    _normals,
    _photo_refine,
    _rz,
    _score,
    _score_batch,
    _Scored,
    _to_plane,
)
from ditto_core.registration_views import TableView, prepare_demo_view, prepare_view, view_model
from ditto_core.rigid import RigidFit, transform_points
from ditto_core.segment.tabletop import TabletopConfig

__all__ = [
    "RegistrationConfig",
    "TableView",
    "Registration",
    "prepare_view",
    "prepare_demo_view",
    "register_on_table",
    "score_transform",
]


@dataclass(frozen=True)
class RegistrationConfig:
    """Options of :func:`register_on_table`."""

    # Yaw hypotheses per candidate, evenly spaced over 360 deg (plus every seed transform); 16 x 20 ICP
    # iterations converge where 24 x 10 left the right yaw of the 60 deg synthetic case 16 mm off.
    yaw_hypotheses: int = 16
    # Live segments tried, best appearance/size first (plus the seeds' locations).
    max_candidates: int = 3
    # Demo object points used (random subset; the cloud of a 640x480 view has thousands).
    max_source_points: int = 400
    icp_source_points: int = 200
    max_target_points: int = 2500
    coverage_points: int = 800
    # Batched ICP: iterations and the correspondence distance schedule (m), coarse to fine.
    icp_iterations: int = 20
    icp_distances: tuple[float, ...] = (0.03, 0.015, 0.008)
    # Live points this far (m) beyond the demo object's horizontal radius around a candidate are ignored.
    search_margin: float = 0.04
    # A moved point agrees with the live depth within consistency + consistency_z2 * z^2 metres.
    consistency: float = 0.006
    consistency_z2: float = 0.006
    # Score = fitness - violation_weight * violation + coverage_weight * coverage
    #         + photometric_weight * NCC + feature_weight * min(1, agreeing matches / 12).
    violation_weight: float = 2.0
    coverage_weight: float = 0.5
    photometric_weight: float = 0.6
    feature_weight: float = 0.3
    # Local refinement of the best refine_top distinct hypotheses: a grid of (2 refine_grid + 1)^2 in-plane
    # shifts (refine_shift m apart, then 1/2 and 1/4 of that) x 7 yaws (0.02 rad apart, then 0.01, 0.005),
    # scored geometrically and photometrically. The wide grid (+-8 mm, then +-4, +-2) reaches the pose whose
    # photometric evidence is sharp (a few mm) from an ICP result ~1 cm off (the 60 deg synthetic case: with
    # +-9/4.5/2.25 mm of 3 mm steps, or +-2-step finer grids, it stays 2-4 mm off and the 180 deg flip ties).
    refine_top: int = 3
    refine_grid: int = 4
    refine_shift: float = 0.002
    # Hypotheses within this score of the best are tied: the one with the smallest rotation wins.
    ambiguity: float = 0.02
    # A convincing result: fitness, coverage at least, violation at most these.
    min_fitness: float = 0.6
    min_coverage: float = 0.35
    max_violation: float = 0.12
    # Points closer than this (m) to the table plane are the table, not the object.
    table_clearance: float = 0.004
    # the deterministic numpy plane fit (open3d's parallel segment_plane is not reproducible run to run)
    tabletop: TabletopConfig = field(default_factory=lambda: TabletopConfig(plane_fit="numpy"))
    seed: int = 0


@dataclass(frozen=True)
class Registration:
    """Result of :func:`register_on_table`.

    Attributes:
        T_b_a: (4, 4) demo camera -> live camera (``T_live_demo``), metres.
        fitness: fraction of the moved, front-facing demo points that land on the live surface.
        violation: fraction that would float in front of the live surface (observed free space).
        coverage: fraction of the candidate's live points within 1 cm of the moved demo points.
        photometric: NCC of grey and high-pass values at the consistent points (-1..1).
        features: matcher correspondences within 1 cm under the transform.
        score: the combined score; margin: its lead over the best hypothesis at another place or yaw
            (> 30 deg apart) that is not tied.
        ambiguous: several clearly different hypotheses scored within ``ambiguity`` of the best.
        accepted: fitness, violation and coverage pass the configured limits.
        inliers: (N,) bool, consistent demo points (of the subset used); rmse: their point-to-surface RMSE, m.
        box: [x0, y0, x1, y1] of the moved demo points in the live image.
        hypotheses: how many hypotheses were refined; seconds: wall time.
    """

    T_b_a: np.ndarray
    fitness: float
    violation: float
    coverage: float
    photometric: float
    features: int
    score: float
    margin: float
    ambiguous: bool
    accepted: bool
    inliers: np.ndarray
    rmse: float
    box: list[int] | None
    hypotheses: int
    seconds: float

    @property
    def confidence(self) -> float:
        """0..1: how convincing the fit is (fitness less violations, scaled by coverage)."""
        geo = self.fitness - 2.0 * self.violation
        return float(np.clip(geo * min(1.0, self.coverage / 0.6), 0.0, 1.0))

    def to_fit(self) -> RigidFit:
        return RigidFit(T_b_a=self.T_b_a, inliers=self.inliers, rmse=self.rmse)


def _yaw_shift(view_a: TableView, view_b: TableView, T: np.ndarray) -> tuple[float, np.ndarray]:
    """A camera-a -> camera-b transform projected onto the tabletop prior: (yaw, in-plane shift (2,))."""
    # plane-frame transform: q_b = E_b^T (T (E_a s + o_a) - o_b)
    R = view_b.E.T @ T[:3, :3] @ view_a.E
    t = view_b.E.T @ (T[:3, :3] @ view_a.origin + T[:3, 3] - view_b.origin)
    return float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])), t[:2]


def _camera_transform(view_a: TableView, view_b: TableView, yaw: float, shift: np.ndarray) -> np.ndarray:
    """The camera-a -> camera-b (4, 4) transform of a plane-frame yaw and in-plane shift."""
    A = np.eye(4)
    A[:3, :3], A[:3, 3] = view_a.E.T, -view_a.E.T @ view_a.origin
    M = np.eye(4)
    M[:3, :3], M[:2, 3] = _rz(np.asarray(yaw)), shift
    B = np.eye(4)
    B[:3, :3], B[:3, 3] = view_b.E, view_b.origin
    return B @ M @ A


def _nearest_facing(
    tree: object, qx: np.ndarray, qy: np.ndarray, qz: np.ndarray, facing: np.ndarray, dmax: float
) -> tuple[np.ndarray, np.ndarray]:
    """(H, N) distance and index of the nearest target within ``dmax`` of every facing point (one KD-tree query
    for all hypotheses); a point that does not face the camera, or has no target that near, gets inf and 0."""
    sel = np.flatnonzero(facing.ravel())
    d = np.full(qx.size, np.inf)
    idx = np.zeros(qx.size, dtype=np.intp)
    if sel.size:
        q = np.stack([qx.ravel()[sel], qy.ravel()[sel], qz.ravel()[sel]], axis=-1)
        ds, ids = tree.query(q, k=1, distance_upper_bound=dmax)  # type: ignore[attr-defined]
        hit = np.isfinite(ds)
        d[sel[hit]], idx[sel[hit]] = ds[hit], ids[hit]
    return d.reshape(qx.shape), idx.reshape(qx.shape)


def _icp_schedule(cfg: RegistrationConfig) -> tuple[list[float], int]:
    """The ICP correspondence distance (m) of each of ``cfg.icp_iterations`` iterations -- coarse to fine,
    ``icp_iterations // len(icp_distances)`` per distance, the rest at the finest -- and how many iterations
    come before the finest distance."""
    dists = cfg.icp_distances
    per = max(1, cfg.icp_iterations // len(dists))
    stages = [min(it // per, len(dists) - 1) for it in range(cfg.icp_iterations)]
    return [dists[k] for k in stages], sum(k < len(dists) - 1 for k in stages)


def _icp(
    src: np.ndarray, src_n: np.ndarray, eye: np.ndarray, tree: object, tgt: np.ndarray, tgt_n: np.ndarray,
    yaw: np.ndarray, shift: np.ndarray, cfg: RegistrationConfig, *, schedule: Sequence[float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Batched 3-DoF (yaw, in-plane shift) point-to-plane ICP of H hypotheses; plane-frame coordinates.

    src/src_n: (N, 3) demo points and normals; eye: (3,) the live camera centre; tgt/tgt_n: (M, 3) live points
    and normals; yaw (H,), shift (H, 2). Only demo points facing the live camera under a hypothesis take part
    (the demo saw sides the live camera may not). Every quantity is an (H, N) array (no per-hypothesis Python
    loop); one KD-tree query per iteration for all hypotheses. ``schedule``: the correspondence distance of
    each iteration (default: :func:`_icp_schedule`'s)."""
    yaw, shift = yaw.astype(np.float64).copy(), shift.astype(np.float64).copy()
    # contiguous coordinate rows (1, N): the same values, faster broadcasting than strided columns
    sx, sy, sz = (np.ascontiguousarray(c)[None] for c in src.T)
    mx, my, mz = (np.ascontiguousarray(c)[None] for c in src_n.T)
    tgtT, tgt_nT = np.ascontiguousarray(tgt.T), np.ascontiguousarray(tgt_n.T)  # (3, M): one row per coordinate
    for dmax in _icp_schedule(cfg)[0] if schedule is None else schedule:
        co, si = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        qx = co * sx - si * sy + shift[:, :1]
        qy = si * sx + co * sy + shift[:, 1:]
        qz = np.broadcast_to(sz, qx.shape)
        facing = (co * mx - si * my) * (eye[0] - qx) + (si * mx + co * my) * (eye[1] - qy) + mz * (eye[2] - qz) > 0
        # only the facing points are looked up: the others take no part (zero weight), whatever their neighbour
        d, idx = _nearest_facing(tree, qx, qy, qz, facing, dmax)
        ok = np.isfinite(d) & facing
        nx, ny, nz = (c[idx] for c in tgt_nT)  # (H, N) each
        tx, ty, tz = (c[idx] for c in tgtT)
        ex, ey, ez = qx - tx, qy - ty, qz - tz
        okf = ok.astype(np.float64)
        cnt = np.maximum(okf.sum(1), 1.0)
        cx, cy = (qx * okf).sum(1) / cnt, (qy * okf).sum(1) / cnt
        dx, dy = qx - cx[:, None], qy - cy[:, None]
        r = nx * ex + ny * ey + nz * ez
        # residual Jacobian w.r.t. (yaw about the hypothesis centroid, shift x, shift y): (ny dx - nx dy, nx, ny)
        w = okf * np.minimum(1.0, 0.003 / np.maximum(np.abs(r), 1e-9))  # Huber, 3 mm
        J = np.stack([ny * dx - nx * dy, nx, ny], axis=-1)  # (H, N, 3)
        Jw = J * w[..., None]
        A = np.einsum("hni,hnj->hij", Jw, J)
        b = np.einsum("hni,hn->hi", Jw, r)
        # a small point-to-point term (weight 0.05 per point) keeps sliding along flat faces determined:
        # d(ex, ey)/d(yaw, tx, ty) = ((-dy, dx), (1, 0), (0, 1)); sums over the valid points
        wp = 0.05 * okf
        s_dx, s_dy = (wp * dx).sum(1), (wp * dy).sum(1)
        s_ex, s_ey = (wp * ex).sum(1), (wp * ey).sum(1)
        A[:, 0, 0] += (wp * (dx * dx + dy * dy)).sum(1)
        A[:, 0, 1] -= s_dy
        A[:, 1, 0] -= s_dy
        A[:, 0, 2] += s_dx
        A[:, 2, 0] += s_dx
        s_w = wp.sum(1)
        A[:, 1, 1] += s_w
        A[:, 2, 2] += s_w
        b[:, 0] += (wp * (dx * ey - dy * ex)).sum(1)
        b[:, 1] += s_ex
        b[:, 2] += s_ey
        A += 1e-6 * np.eye(3) * cnt[:, None, None]
        delta = -np.linalg.solve(A, b[..., None])[..., 0]
        delta[:, 0] = np.clip(delta[:, 0], -0.3, 0.3)
        # q' = Rz(dth) (q - c) + c + dt  ->  yaw += dth, shift = Rz(dth) (shift - c) + c + dt
        c2 = np.stack([cx, cy], axis=1)
        Rd = _rz(delta[:, 0])[:, :2, :2]
        shift = np.einsum("hij,hj->hi", Rd, shift - c2) + c2 + delta[:, 1:]
        yaw = yaw + delta[:, 0]
    return yaw, shift


def _pose_key(yaw: float, shift: np.ndarray) -> tuple[int, ...]:
    """A hypothesis' (yaw, in-plane shift) rounded to 0.05 rad and 4 mm: equal keys are the same pose."""
    return (int(np.round(((yaw + np.pi) % (2 * np.pi)) / 0.05)), *(int(v) for v in np.round(shift / 0.004)))


def _staged_icp(
    src: np.ndarray, src_n: np.ndarray, eye: np.ndarray, tree: object, tgt: np.ndarray, tgt_n: np.ndarray,
    yaw: np.ndarray, shift: np.ndarray, cfg: RegistrationConfig,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """:func:`_icp` over ``cfg.icp_distances``, the hypotheses that have converged to the same pose (the same
    :func:`_pose_key`) before the finest distance continued as one: (H,) yaws and (H, 2) shifts, a merged
    hypothesis' result repeated for each of its starts."""
    schedule, coarse = _icp_schedule(cfg)
    if coarse == 0 or coarse == len(schedule):
        return _icp(src, src_n, eye, tree, tgt, tgt_n, yaw, shift, cfg, schedule=schedule)
    # the same schedule as one _icp call, split where the finest distance begins
    y1, s1 = _icp(src, src_n, eye, tree, tgt, tgt_n, yaw, shift, cfg, schedule=schedule[:coarse])
    first: dict[tuple[int, ...], int] = {}
    owner = np.array([first.setdefault(_pose_key(float(y), s), i) for i, (y, s) in enumerate(zip(y1, s1, strict=True))])
    uniq = np.unique(owner)
    y2, s2 = _icp(src, src_n, eye, tree, tgt, tgt_n, y1[uniq], s1[uniq], cfg, schedule=schedule[coarse:])
    pos = np.searchsorted(uniq, owner)
    return y2[pos], s2[pos]


def _candidates(model: _Model, live: TableView, cfg: RegistrationConfig) -> list[np.ndarray]:
    """Plane-frame (x, y) centres of the live segments most like the demo object, best first."""
    ranked: list[tuple[float, np.ndarray]] = []
    for s in live.segment_shapes:  # computed once per live view
        appearance = float(np.sum(np.sqrt(model.hist * s.hist)))  # Bhattacharyya coefficient
        size = np.exp(-abs(np.log(max(s.height, 0.005) / max(model.height, 0.005))))
        size *= np.exp(-abs(np.log(max(s.radius, 0.005) / max(model.radius, 0.005))))
        ranked.append((appearance + 0.5 * size, s.centre))
    ranked.sort(key=lambda x: -x[0])
    return [c for _, c in ranked[: cfg.max_candidates]]


def register_on_table(
    demo: TableView,
    mask: np.ndarray,
    live: TableView,
    *,
    seeds: Sequence[np.ndarray] = (),
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
    config: RegistrationConfig | None = None,
) -> Registration | None:
    """Register the demo object (``mask`` on ``demo``) onto the live view under the tabletop prior.

    Args:
        demo: the demo start image (:func:`prepare_view` without segments); mask: (H, W) bool, the object.
        live: the live image (:func:`prepare_view` with segments).
        seeds: (4, 4) demo->live transforms to try as well (e.g. a matcher's RANSAC fit).
        pairs: matched 3D points (demo camera (N, 3), live camera (N, 3)) counted as extra evidence.

    Returns:
        The best :class:`Registration` (check ``accepted``), or None when there is nothing to register
        (no demo points, no candidate and no seed).
    """
    import time

    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    cfg = config or RegistrationConfig()
    rng = np.random.default_rng(cfg.seed)
    model = view_model(demo, mask, cfg, rng)
    if model is None:
        return None
    # live points standing on the table, plane frame
    ql = live.cloud[1]
    ql = ql[(ql[:, 2] > cfg.table_clearance) & (ql[:, 2] < model.height + 0.05)]
    centres = _candidates(model, live, cfg)
    seed_hyp = [_yaw_shift(demo, live, np.asarray(S, dtype=np.float64)) for S in seeds]
    src_c = np.median(model.plane[:, :2], axis=0)
    extra = [_rz(np.asarray(yaw))[:2, :2] @ src_c + shift for yaw, shift in seed_hyp]
    if pairs is not None and pairs[1].shape[0] >= 3:
        # where the matches land in the live image, even when too few for a RANSAC fit (re-detection's box)
        extra.append(np.median(_to_plane(live, pairs[1])[:, :2], axis=0))
    for c in extra:
        if all(np.linalg.norm(c - x) > 0.02 for x in centres):
            centres.append(c)
    if not centres or ql.shape[0] < 10:
        return None
    yaws = np.linspace(-np.pi, np.pi, cfg.yaw_hypotheses, endpoint=False)
    scored: list[_Scored] = []
    contexts: list[tuple[object, np.ndarray, np.ndarray, np.ndarray]] = []
    n_hyp = 0
    k = cfg.icp_source_points
    eye = -np.einsum("ji,j->i", live.E, live.origin)
    for c in centres:
        near = np.linalg.norm(ql[:, :2] - c, axis=1) < model.radius + cfg.search_margin
        tgt = ql[near]
        if tgt.shape[0] < 10:
            continue
        if tgt.shape[0] > cfg.max_target_points:
            tgt = tgt[rng.choice(tgt.shape[0], cfg.max_target_points, replace=False)]
        cam_pt = np.einsum("ij,nj->ni", live.E, tgt) + live.origin
        tgt_n = np.einsum("ji,nj->ni", live.E, _normals(cam_pt, np.zeros(3)))
        tree = cKDTree(tgt, leafsize=32)
        y0 = [*yaws]
        s0 = [c - _rz(np.asarray(y))[:2, :2] @ src_c for y in yaws]
        for yaw, shift in seed_hyp:
            if np.linalg.norm(_rz(np.asarray(yaw))[:2, :2] @ src_c + shift - c) < model.radius + cfg.search_margin:
                y0.append(yaw)
                s0.append(shift)
        yaw_r, shift_r = _staged_icp(
            model.plane[:k], model.plane_normals[:k], eye, tree, tgt, tgt_n, np.asarray(y0), np.asarray(s0), cfg
        )
        n_hyp += len(y0)
        region = tgt[tgt[:, 2] > cfg.table_clearance + 0.004][: cfg.coverage_points]
        region_cam = np.einsum("ij,nj->ni", live.E, region) + live.origin
        seen: set[tuple[int, ...]] = set()
        keep = []
        for i, (y, s) in enumerate(zip(yaw_r, shift_r, strict=True)):
            key = _pose_key(float(y), s)
            if key in seen:  # hypotheses that converged to the same pose are scored once
                continue
            seen.add(key)
            keep.append(i)
        Ts = np.stack([_camera_transform(demo, live, float(yaw_r[i]), shift_r[i]) for i in keep])
        for i, sc in zip(keep, _score_batch(model, live, Ts, yaw_r[keep], region_cam, pairs, cfg), strict=True):
            scored.append(dataclasses.replace(sc, shift=shift_r[i], candidate=len(contexts)))
        contexts.append((tree, tgt, tgt_n, region_cam))
    if not scored:
        return None
    # refine the best hypothesis of each distinct place/yaw (up to refine_top) by a batched local search over
    # in-plane shifts and yaws, scored geometrically and photometrically: the ICP's few-mm bias on partial views
    # blurs the photometric evidence that tells a box's faces or a can's label apart
    scored.sort(key=lambda s: -s.score)
    tops: list[_Scored] = []
    for s in scored:
        if len(tops) >= cfg.refine_top:
            break
        if all(_distinct(s, t) for t in tops):
            tops.append(s)
    final: list[_Scored] = []
    for s in tops:
        y, sh = s.yaw, s.shift
        for step in (cfg.refine_shift, cfg.refine_shift / 2, cfg.refine_shift / 4):
            y, sh = _photo_refine(model, demo, live, y, sh, src_c, step, cfg)
        n_hyp += 1
        T = _camera_transform(demo, live, y, sh)
        sc = _score(model, demo, live, T, y, contexts[s.candidate][3], pairs, cfg)
        final.append(dataclasses.replace(sc, shift=sh, candidate=s.candidate) if sc.score > s.score else s)
    final += scored[len(tops) :]
    scored = final
    best_score = max(s.score for s in scored)
    tied = [s for s in scored if s.score >= best_score - cfg.ambiguity]
    best = min(tied, key=lambda s: s.rotation)  # a symmetric object: prefer the smallest rotation

    ambiguous = any(_distinct(s, best) for s in tied)
    others = [s.score for s in scored if _distinct(s, best) and s.score < best_score - cfg.ambiguity]
    margin = best.score - max(others) if others else best.score
    accepted = (
        best.fitness >= cfg.min_fitness and best.violation <= cfg.max_violation and best.coverage >= cfg.min_coverage
    )
    return Registration(
        T_b_a=best.T, fitness=best.fitness, violation=best.violation, coverage=best.coverage,
        photometric=best.photometric, features=best.features, score=best.score, margin=float(margin),
        ambiguous=ambiguous, accepted=bool(accepted), inliers=best.inliers, rmse=best.rmse, box=best.box,
        hypotheses=n_hyp, seconds=time.perf_counter() - t0,
    )  # fmt: skip


def score_transform(
    demo: TableView,
    mask: np.ndarray,
    live: TableView,
    T: np.ndarray,
    *,
    pairs: tuple[np.ndarray, np.ndarray] | None = None,
    config: RegistrationConfig | None = None,
) -> Registration | None:
    """The scores of one given demo->live transform (e.g. a matcher's fit), without any search; None when the
    demo mask has (almost) no valid depth."""
    import time

    t0 = time.perf_counter()
    cfg = config or RegistrationConfig()
    model = view_model(demo, mask, cfg, np.random.default_rng(cfg.seed))
    if model is None:
        return None
    T = np.asarray(T, dtype=np.float64)
    place = _to_plane(live, transform_points(T, model.cam.mean(axis=0, keepdims=True)))[0, :2]
    pts, ql = live.cloud
    sel = (ql[:, 2] > cfg.table_clearance + 0.004) & (ql[:, 2] < model.height + 0.05)
    sel &= np.linalg.norm(ql[:, :2] - place, axis=1) < model.radius + cfg.search_margin
    region = pts[sel]
    if region.shape[0] > cfg.coverage_points:
        region = region[np.random.default_rng(cfg.seed).choice(region.shape[0], cfg.coverage_points, replace=False)]
    s = _score(model, demo, live, T, _yaw_shift(demo, live, T)[0], region, pairs, cfg)
    accepted = s.fitness >= cfg.min_fitness and s.violation <= cfg.max_violation and s.coverage >= cfg.min_coverage
    return Registration(
        T_b_a=T, fitness=s.fitness, violation=s.violation, coverage=s.coverage, photometric=s.photometric,
        features=s.features, score=s.score, margin=0.0, ambiguous=False, accepted=bool(accepted), inliers=s.inliers,
        rmse=s.rmse, box=s.box, hypotheses=1, seconds=time.perf_counter() - t0,
    )  # fmt: skip
