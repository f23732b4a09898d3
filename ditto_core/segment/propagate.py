"""Mask propagation along a demonstration: dense flow, a rigid fit per object, re-fit to depth.

Each object candidate (a segment of the hand-free first frame) keeps its first-frame points as a
model. Between frames t-1 and t the dense DIS flow of its visible pixels gives 3D correspondences
(lifted with both depth maps), a RANSAC rigid fit moves the model, and the moved model rendered
into frame t (a small z-buffer) predicts the object's silhouette and depth. The mask is then
re-fitted to the depth image: predicted pixels whose measured depth agrees (visible), minus the
hand, plus the depth-continuous pixels standing above the table next to them (surfaces the model
had not seen). The paper tracks with RAFT (Sec. III-A); DIS plays that role on the CPU. When the
hand hides most of a held object, the step is fitted on the object's and the holding hand's pixels
together (they move as one), see ``segment_recording``.

The colour models (:mod:`ditto_core.segment.colors`) and the shared per-frame depth arrays
(:mod:`ditto_core.segment.frame_arrays`) live in their own modules and are re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ditto_core.camera import Intrinsics, lift_pixels, mask_bounds, project_points, valid_depth
from ditto_core.errors import InvalidConfig
from ditto_core.rigid import rotation_angle
from ditto_core.segment.colors import ColorModel, color_reclaim, color_veto
from ditto_core.segment.frame_arrays import box_slices, depth_squared, depth_valid, freeze_depth

__all__ = [
    "PropagateConfig",
    "DenseFlow",
    "RigidStep",
    "fit_rigid",
    "render_points",
    "visible_mask",
    "grow_mask",
    "track_step",
    "split_static",
    "correspondences_3d",
    "complete_edges",
    "fill_pinholes",
    "ColorModel",
    "color_veto",
    "color_reclaim",
    "box_slices",
    "depth_squared",
    "depth_valid",
    "freeze_depth",
]


@dataclass(frozen=True)
class PropagateConfig:
    """Options of the tracking and the mask re-fit."""

    flow_preset: str = "medium"  # DIS preset: ultrafast | fast | medium
    flow_scale: float = 0.5  # flow computed at this fraction of the resolution (speed, large motions)
    fb_threshold: float = 1.5  # px, forward-backward consistency of the flow
    max_points: int = 1000  # correspondences per object and step (random subset)
    ransac_threshold: float = 0.006  # m, rigid-fit inlier distance
    ransac_iterations: int = 64
    two_motion_fraction: float = 0.2  # a touched segment splits into static + moving parts of at least this share
    prior_threshold: float = 0.012  # m: a moving correspondence agrees with the part's previous step (split_static)
    static_flow: float = 0.15  # px: an object whose flow is this small (90th percentile) did not move
    min_inliers: int = 25  # fewer: the object keeps its previous pose for this step
    # a plain step's RANSAC consensus must hold this share of the correspondences, else the flow does not
    # describe one rigid motion (fingers closing over a ball drag its occluded pixels along): no step
    min_inlier_fraction: float = 0.5
    # a plain step fitted on the correspondences of fewer than this share of the sampled pixels (the others lost
    # their flow: the object is being covered) that turns the object by more than covered_max_rotation degrees
    # is the flow of what covers it (fingers closing over a ball from above, fitted as a turn about a few
    # points): no step
    covered_fraction: float = 0.25
    covered_max_rotation: float = 30.0
    model_points: int = 20000  # at most this many model points per object
    splat_close: int = 5  # px, closing kernel of the rendered silhouette
    depth_tolerance: float = 0.02  # m (+ 0.02 m per m^2 of depth): measured vs rendered depth
    grow_radius: int = 12  # px, how far the mask may grow beyond the rendered silhouette
    grow_edge: float = 0.02  # m per m of depth, depth discontinuity that stops the growth
    seed: int = 0


@dataclass(frozen=True)
class RigidStep:
    """One fitted step: ``T`` (4, 4) maps frame t-1 camera points of the object to frame t."""

    T: np.ndarray
    inliers: int
    ok: bool


class DenseFlow:
    """Forward and backward dense DIS flow of a frame pair, computed once and shared by all objects.

    Computed at ``scale`` of the image size and upsampled: at half resolution the "medium" preset is
    as accurate as "fast" at full resolution for the rigid fit, twice as fast, and follows the
    several-centimetre-per-frame motions of a carried object that defeat "fast" at full resolution.
    """

    def __init__(self, preset: str = "medium", scale: float = 0.5) -> None:
        presets = {
            "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
            "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
            "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
        }
        if preset not in presets:
            raise InvalidConfig(f"unknown DIS preset {preset!r}; valid options are {', '.join(presets)}")
        if not 0 < scale <= 1:
            raise InvalidConfig(f"flow scale must be in (0, 1], got {scale}")
        self._preset = presets[preset]
        self._scale = float(scale)

    def __call__(self, rgb_a: np.ndarray, rgb_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(forward a->b, backward b->a) flows, each (H, W, 2) float32 pixels of the full image."""
        return self.between(self.prepare(rgb_a), self.prepare(rgb_b), rgb_a.shape[:2])

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        """The flow's input for one (H, W, 3) uint8 RGB frame (grey, at ``scale``): a video's frames are each
        prepared once, for the pair before and the pair after them."""
        g = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        if self._scale < 1:
            h, w = g.shape
            size = (max(round(w * self._scale), 8), max(round(h * self._scale), 8))
            g = cv2.resize(g, size, interpolation=cv2.INTER_AREA)
        return g

    def between(self, ga: np.ndarray, gb: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(forward, backward) flows between two :meth:`prepare`-d frames, upsampled to the (H, W) ``shape``."""
        h, w = int(shape[0]), int(shape[1])
        dis = cv2.DISOpticalFlow.create(self._preset)
        fw = dis.calc(ga, gb, None)  # type: ignore[call-overload]
        bw = dis.calc(gb, ga, None)  # type: ignore[call-overload]
        if self._scale < 1:
            s = np.array([w / ga.shape[1], h / ga.shape[0]], dtype=np.float32)
            fw = cv2.resize(fw, (w, h), interpolation=cv2.INTER_LINEAR)
            bw = cv2.resize(bw, (w, h), interpolation=cv2.INTER_LINEAR)
            fw *= s  # in place: the same float32 products
            bw *= s
        return fw, bw


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched least-squares rotation+translation (Arun 1987): a, b (B, N, 3) -> (B, 4, 4) with b ~ T a."""
    ca, cb = a.mean(axis=1, keepdims=True), b.mean(axis=1, keepdims=True)
    H = np.einsum("bni,bnj->bij", a - ca, b - cb)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.einsum("bij,bjk->bik", Vt.transpose(0, 2, 1), U.transpose(0, 2, 1))))
    D = np.tile(np.eye(3), (a.shape[0], 1, 1))
    D[:, 2, 2] = d
    R = np.einsum("bij,bjk,bkl->bil", Vt.transpose(0, 2, 1), D, U.transpose(0, 2, 1))
    t = cb[:, 0] - np.einsum("bij,bj->bi", R, ca[:, 0])
    T = np.tile(np.eye(4), (a.shape[0], 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    return T


def fit_rigid(
    a: np.ndarray, b: np.ndarray, *, threshold: float, iterations: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """RANSAC rigid fit ``b ~ T a`` of (N, 3) point sets; returns (T (4, 4), inlier mask (N,)).

    A fixed, small number of hypotheses evaluated in one batch: consecutive frames have few outliers
    after the flow's forward-backward check, and this runs for every object on every frame (the
    adaptive ``ditto_core.rigid.fit_rigid_ransac`` is the general-purpose one).
    """
    n = a.shape[0]
    if n < 3:
        return np.eye(4), np.zeros(n, dtype=bool)
    idx = rng.integers(0, n, size=(iterations, 3))
    T = _kabsch(a[idx], b[idx])
    pred = np.matmul(a[None], T[:, :3, :3].transpose(0, 2, 1)) + T[:, None, :3, 3]
    inl = np.linalg.norm(pred - b[None], axis=2) < threshold
    best = int(np.argmax(inl.sum(axis=1)))
    keep = inl[best]
    if keep.sum() < 3:
        return np.eye(4), keep
    for _ in range(2):  # least-squares refit on the inliers, then re-select
        Tb = _kabsch(a[keep][None], b[keep][None])[0]
        res = np.linalg.norm(a @ Tb[:3, :3].T + Tb[:3, 3] - b, axis=1)
        keep = res < threshold
        if keep.sum() < 3:
            break
    return Tb, keep


def correspondences_3d(
    flow: tuple[np.ndarray, np.ndarray],
    depth_a: np.ndarray,
    depth_b: np.ndarray,
    mask_a: np.ndarray,
    K: Intrinsics,
    cfg: PropagateConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Flow correspondences of ``mask_a`` lifted with both depth maps.

    Returns:
        A, B (M, 3) metres camera frame (frame a, frame b), forward-backward consistent, valid depth in
        both; and the 90th percentile of the flow magnitude in px (to recognise objects at rest).
    """
    fw, bw = flow
    empty = np.zeros((0, 3))
    sl = box_slices(mask_a)
    if sl is None:
        return empty, empty, 0.0
    vs, us = np.nonzero(mask_a[sl] & valid_depth(depth_a[sl]))  # row-major in the box = row-major in the image
    if us.size == 0:
        return empty, empty, 0.0
    vs, us = vs + sl[0].start, us + sl[1].start
    if us.size > cfg.max_points:
        sel = rng.choice(us.size, cfg.max_points, replace=False)
        vs, us = vs[sel], us[sel]
    pa = np.stack([us, vs], axis=1).astype(np.float64)
    pb = pa + fw[vs, us].astype(np.float64)
    h, w = depth_a.shape
    mu, mv = pb[:, 0].astype(np.float32).reshape(-1, 1), pb[:, 1].astype(np.float32).reshape(-1, 1)
    back = cv2.remap(bw, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 2)
    ok = np.linalg.norm(pb + back - pa, axis=1) < cfg.fb_threshold
    ub, vb = np.round(pb[:, 0]).astype(int), np.round(pb[:, 1]).astype(int)
    ok &= (ub >= 0) & (ub < w) & (vb >= 0) & (vb < h)
    pa, pb, ub, vb, vs, us = pa[ok], pb[ok], ub[ok], vb[ok], vs[ok], us[ok]
    if pa.shape[0] == 0:
        return empty, empty, 0.0
    mag = float(np.percentile(np.abs(pb - pa).max(axis=1), 90))
    za, zb = depth_a[vs, us], depth_b[vb, ub]
    good = np.isfinite(zb) & (zb > 0)
    return lift_pixels(pa[good], za[good], K), lift_pixels(pb[good], zb[good], K), mag


def track_step(
    flow: tuple[np.ndarray, np.ndarray],
    depth_a: np.ndarray,
    depth_b: np.ndarray,
    mask_a: np.ndarray,
    K: Intrinsics,
    cfg: PropagateConfig,
    rng: np.random.Generator,
    *,
    check: tuple[np.ndarray, np.ndarray] | None = None,
    prefer_moving: bool = False,
    prior: np.ndarray | None = None,
    slowing: bool = False,
) -> RigidStep:
    """Rigid motion of the object visible in ``mask_a`` from frame a to frame b (flow + depth + RANSAC).

    ``check``: (A, B) correspondences of the object's own pixels; when given (the step was fitted on
    object + hand pixels), the step is only accepted if at least half of them agree with it.
    ``prefer_moving``: the segment is touched by the hand; when its correspondences hold two rigid
    motions, a static part and a moving one (the carcass and the pulled drawer of one frame-0
    segment), follow the moving part: the manipulated object is what moves (:func:`split_static`).
    ``prior``: with ``prefer_moving``, the part's previous step ((4, 4), frame a-1 -> a) when it was moving:
    a moving part that has become a minority of the correspondences (a door turning edge-on) is still
    followed where enough of them agree with that step (:func:`split_static`). ``slowing``: with
    ``prefer_moving``, the part moved in its previous step: it is still followed when it slows below the fit
    threshold (:func:`split_static`).
    """
    A, B, mag = correspondences_3d(flow, depth_a, depth_b, mask_a, K, cfg, rng)
    if A.shape[0] < cfg.min_inliers:
        return RigidStep(np.eye(4), int(A.shape[0]), False)
    if check is None and mag < cfg.static_flow:
        return RigidStep(np.eye(4), int(A.shape[0]), True)  # at rest: skip the fit (and its noise)
    if prefer_moving and check is None:
        moving = split_static(A, B, cfg, rng, prior=prior, slowing=slowing)
        if moving is not None:
            return moving
    T, inl = fit_rigid(A, B, threshold=cfg.ransac_threshold, iterations=cfg.ransac_iterations, rng=rng)
    n_in = int(inl.sum())
    if n_in < cfg.min_inliers or (check is None and n_in < cfg.min_inlier_fraction * A.shape[0]):
        return RigidStep(np.eye(4), n_in, False)
    if check is None and _covered_turn(T, A.shape[0], mask_a, depth_a, cfg):
        return RigidStep(np.eye(4), n_in, False)
    if check is not None and check[0].shape[0] >= 10:
        res = np.linalg.norm(check[0] @ T[:3, :3].T + T[:3, 3] - check[1], axis=1)
        if float(np.mean(res < 2 * cfg.ransac_threshold)) < 0.5:
            return RigidStep(np.eye(4), n_in, False)
    return RigidStep(T, n_in, True)


def _covered_turn(T: np.ndarray, n_corr: int, mask_a: np.ndarray, depth_a: np.ndarray, cfg: PropagateConfig) -> bool:
    """Whether the step ``T`` (4, 4) turns the object by more than ``covered_max_rotation`` degrees on the
    correspondences (``n_corr``) of fewer than ``covered_fraction`` of the pixels of ``mask_a`` (H, W) that
    :func:`correspondences_3d` samples (valid depth, at most ``max_points``): the object's pixels are being
    covered, and the flow that survives is the cover's (seed-23 tennisball demo_1: 40 of 631, 69 degrees)."""
    if np.degrees(rotation_angle(T)) <= cfg.covered_max_rotation:
        return False
    sl = box_slices(mask_a)
    sampled = 0 if sl is None else min(int((mask_a[sl] & valid_depth(depth_a[sl])).sum()), cfg.max_points)
    return n_corr < cfg.covered_fraction * sampled


def split_static(
    A: np.ndarray,
    B: np.ndarray,
    cfg: PropagateConfig,
    rng: np.random.Generator,
    *,
    prior: np.ndarray | None = None,
    slowing: bool = False,
) -> RigidStep | None:
    """The moving part's rigid step when correspondences ``A -> B`` ((N, 3) metres) hold a static part too.

    Two-motion segmentation with one hypothesis known: the identity explains the static part (it
    stays within ``ransac_threshold``); RANSAC on the rest finds the moving part. Returned only when
    both parts hold at least ``two_motion_fraction`` of the correspondences and the moving part's
    motion is larger than the fit threshold; None otherwise (one rigid object).

    ``prior`` ((4, 4), the moving part's previous step): when the static part is there but the moving
    part has become a minority (a door turning edge-on shows a strip, the carcass all of its inside),
    the moving part is the non-static correspondences that agree with the prior within
    ``prior_threshold`` (a constant-velocity prediction: for a hinge, the same rotation about the same
    axis), at least ``min_inliers`` of them; its step is refitted on them (:func:`_follow_prior`). Without a
    prior, a part that was moving (``slowing``) and is now slower than the fit threshold is split at half of it
    (:func:`_split_slow`; not a part starting from rest, whose first small steps hold the hand's pixels too).
    """
    n = A.shape[0]
    need = max(cfg.min_inliers, int(cfg.two_motion_fraction * n))
    still = np.linalg.norm(B - A, axis=1) < cfg.ransac_threshold
    if int(still.sum()) < need:
        return None
    if int((~still).sum()) >= need:
        T, inl = fit_rigid(
            A[~still], B[~still], threshold=cfg.ransac_threshold, iterations=cfg.ransac_iterations, rng=rng
        )
        if int(inl.sum()) >= need:
            Am = A[~still][inl]
            if float(np.median(np.linalg.norm(Am @ T[:3, :3].T + T[:3, 3] - Am, axis=1))) >= cfg.ransac_threshold:
                return RigidStep(T, int(inl.sum()), True)
    if prior is None:
        return _split_slow(A, B, cfg, need) if slowing else None
    return _follow_prior(A[~still], B[~still], prior, cfg)


def _split_slow(A: np.ndarray, B: np.ndarray, cfg: PropagateConfig, need: int) -> RigidStep | None:
    """:func:`split_static` for a part moving less than the fit threshold per frame (a drawer slowing to its stop).

    At a step below ``ransac_threshold`` the identity explains the moving part too, so the test above sees one
    static object, and one rigid fit of all the correspondences lands between the two motions (drawer_open seed-11
    demo_1: 2.7 mm for the drawer's 5.3, the carcass's 0 mm; the hand then moved 2.8 px "relative to" the drawer
    it held and the release came 4 frames early). At half the threshold (the static part's flow and depth noise is
    mostly below it) the moving part is the rest, fitted at that threshold, accepted when it holds ``need``
    correspondences, moved by at least that much (median), and the step does not explain most of the static part
    (two motions, not a slowly turning rigid object whose points near the axis barely move). Its RANSAC draws from
    its own generator (``cfg.seed``): a test that finds no split leaves the tracking's random stream as it was.
    """
    rng = np.random.default_rng(cfg.seed)
    tight = 0.5 * cfg.ransac_threshold
    still = np.linalg.norm(B - A, axis=1) < tight
    if int(still.sum()) < need or int((~still).sum()) < need:
        return None
    T, inl = fit_rigid(A[~still], B[~still], threshold=tight, iterations=cfg.ransac_iterations, rng=rng)
    if int(inl.sum()) < need:
        return None
    Am = A[~still][inl]
    if float(np.median(np.linalg.norm(Am @ T[:3, :3].T + T[:3, 3] - Am, axis=1))) < tight:
        return None
    res_static = np.linalg.norm(A[still] @ T[:3, :3].T + T[:3, 3] - B[still], axis=1)
    if float(np.mean(res_static < tight)) >= 0.5:
        return None
    return RigidStep(T, int(inl.sum()), True)


def _follow_prior(A: np.ndarray, B: np.ndarray, prior: np.ndarray, cfg: PropagateConfig) -> RigidStep | None:
    """The moving part's step from the (M, 3) moving correspondences that agree with ``prior`` (4, 4).

    Those within ``prior_threshold`` of the prediction, at least ``min_inliers``; the least-squares refit
    on them replaces the prior only when it explains at least as many of them within ``ransac_threshold``
    (a strip of points constrains a rotation about itself poorly: then the prediction is the better step).
    """
    if A.shape[0] < cfg.min_inliers:
        return None
    res = np.linalg.norm(A @ prior[:3, :3].T + prior[:3, 3] - B, axis=1)
    sel = res < cfg.prior_threshold
    if int(sel.sum()) < cfg.min_inliers:
        return None
    T = _kabsch(A[sel][None], B[sel][None])[0]
    res_T = np.linalg.norm(A[sel] @ T[:3, :3].T + T[:3, 3] - B[sel], axis=1)
    n_T, n_p = int((res_T < cfg.ransac_threshold).sum()), int((res[sel] < cfg.ransac_threshold).sum())
    if n_T >= n_p:
        return RigidStep(T, int(sel.sum()), True)
    return RigidStep(prior.copy(), int(sel.sum()), True)


def render_points(points: np.ndarray, K: Intrinsics, close: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Splat (N, 3) camera-frame points into the image.

    Returns:
        silhouette (H, W) bool (closed with a ``close`` px kernel) and z-buffer (H, W) float32 metres
        (nearest point per pixel, holes inside the silhouette filled by a min filter; inf outside).

    The closing and the hole fill run on the splatted pixels' box plus ``close`` px only: a pixel farther
    from every splat than half the kernel is outside the closed silhouette and no hole's min filter reaches
    past it, so the result is that of the whole image at a fraction of its cost.
    """
    h, w = K.height, K.width
    zbuf = np.full((h, w), np.inf, dtype=np.float32)
    sil_full = np.zeros((h, w), dtype=bool)
    if points.shape[0] == 0:
        return sil_full, zbuf
    uv = project_points(points, K)
    u, v = np.round(uv[:, 0]), np.round(uv[:, 1])
    ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    ui, vi, z = u[ok].astype(np.int64), v[ok].astype(np.int64), points[ok, 2].astype(np.float32)
    if ui.size == 0:
        return sil_full, zbuf
    pad = max(int(close), 1)
    x0, x1 = max(int(ui.min()) - pad, 0), min(int(ui.max()) + pad + 1, w)
    y0, y1 = max(int(vi.min()) - pad, 0), min(int(vi.max()) + pad + 1, h)
    zb = zbuf[y0:y1, x0:x1]  # a view: the box of the full z-buffer
    np.minimum.at(zb, (vi - y0, ui - x0), z)
    hit = np.isfinite(zb)
    k = np.ones((close, close), np.uint8)
    sil = cv2.morphologyEx(hit.astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)
    holes = sil & ~hit
    if holes.any():
        filled = cv2.erode(np.where(hit, zb, np.float32(1e6)), k)
        zb[...] = np.where(holes, filled, zb).astype(np.float32)
        zb[zb >= 1e6] = np.inf
    sil_full[y0:y1, x0:x1] = sil
    return sil_full, zbuf


def visible_mask(
    silhouette: np.ndarray, zbuf: np.ndarray, depth: np.ndarray, exclude: np.ndarray | None, cfg: PropagateConfig
) -> np.ndarray:
    """Rendered pixels whose measured depth agrees with the rendered depth, minus ``exclude`` (the hand)."""
    m = np.zeros(silhouette.shape, dtype=bool)
    sl = box_slices(silhouette)
    if sl is None:
        return m
    d = depth[sl]
    vd = depth_valid(depth)[sl]
    with np.errstate(invalid="ignore"):
        tol = cfg.depth_tolerance + 0.02 * depth_squared(depth)[sl]
        agree = vd & (np.abs(d - zbuf[sl]) < tol)
    box = silhouette[sl] & agree
    if exclude is not None:
        box &= ~exclude[sl]
    m[sl] = box
    return m


def grow_mask(
    seed: np.ndarray,
    region: np.ndarray,
    depth: np.ndarray,
    cfg: PropagateConfig,
    *,
    edges: np.ndarray | None = None,
) -> np.ndarray:
    """Add to ``seed`` the pixels of ``region`` near it that are depth-continuous with it.

    ``region``: (H, W) bool candidate pixels (above the table, not the hand, not another object).
    Growth stays within ``grow_radius`` px of the seed and stops at depth discontinuities
    (``edges``, (H, W) bool, computed from ``depth`` when not given).
    """
    if not seed.any():
        return seed
    from ditto_core.segment.tabletop import depth_edges

    r = int(cfg.grow_radius)
    h, w = seed.shape
    bx0, by0, bx1, by1 = mask_bounds(seed) or (0, 0, 0, 0)  # the seed's box (x1, y1 exclusive)
    y0, y1 = max(by0 - r - 1, 0), min(by1 + r + 1, h)
    x0, x1 = max(bx0 - r - 1, 0), min(bx1 + r + 1, w)
    sl = (slice(y0, y1), slice(x0, x1))
    sd = seed[sl]
    ed = edges[sl] if edges is not None else depth_edges(depth[sl], cfg.grow_edge)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    near = cv2.dilate(sd.astype(np.uint8), k).astype(bool)
    cand = (near & region[sl] & ~ed) | sd
    n, lab = cv2.connectedComponents(cand.astype(np.uint8), connectivity=4)
    hit = np.unique(lab[sd])
    hit = hit[hit > 0]
    out = seed.copy()
    out[sl] |= np.isin(lab, hit)
    return out


def complete_edges(mask: np.ndarray, depth: np.ndarray, exclude: np.ndarray | None = None) -> np.ndarray:
    """Add the 1-px ring around ``mask`` where depth is invalid: sensors drop depth at silhouettes."""
    if not mask.any():
        return mask
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~mask
    add = ring & ~depth_valid(depth)
    if exclude is not None:
        add &= ~exclude
    return mask | add


def fill_pinholes(mask: np.ndarray, max_area: int) -> np.ndarray:
    """``mask`` with its pinholes filled: 4-connected regions outside it of at most ``max_area`` px that it encloses
    (not touching the image border). Per-pixel decisions (likely the colour veto: the holes are shaded pixels of
    a red can or of wood, closer to the hand's colours; their depth agrees with their neighbours') leave 1-2 px
    holes in the object, ~40 per frame on the benchmark's can; a real opening (a ring's, a mug handle's) is
    larger. ``max_area`` <= 0 changes nothing."""
    box = mask_bounds(mask) if max_area > 0 else None
    if box is None:
        return mask
    # on the mask's box plus a 1 px ring (all outside, connected): a region touching the crop's edge is outside
    H, W = mask.shape
    y0, y1, x0, x1 = max(0, box[1] - 1), min(H, box[3] + 1), max(0, box[0] - 1), min(W, box[2] + 1)
    crop = mask[y0:y1, x0:x1]
    n, lab, st, _ = cv2.connectedComponentsWithStats((~crop).astype(np.uint8), connectivity=4)
    x, y, w, h = (st[:, k] for k in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    inner = (x > 0) & (y > 0) & (x + w < crop.shape[1]) & (y + h < crop.shape[0])
    small = (st[:, cv2.CC_STAT_AREA] <= max_area) & inner
    small[0] = False  # label 0: the mask's own pixels
    out = mask.copy()
    out[y0:y1, x0:x1] |= small[lab]
    return out
