"""Articulated objects: split the moving part (drawer, door) from the static carcass of one segment.

In the hand-free frame 0 a drawer front or a cabinet door is flush with its carcass, so the tabletop
clustering returns one segment for both. The manipulated object is what moves: while the hand
touches the segment the tracker follows its moving part (:func:`~ditto_core.segment.propagate.split_static`);
afterwards every frame-0 pixel of the segment is tested against two hypotheses in frames where the
tracked part has moved well away: *static* (the pixel's 3D point stays where it was) and *moving*
(the point moves with the track). A point is consistent with a hypothesis in a frame when the
measured depth at its projection agrees with the hypothesis' depth and the hand does not cover it;
the hypothesis with more consistent frames labels the pixel. When both parts are substantial the
track keeps the moving pixels as its model and the static ones become a ``carcass`` track that
stays put, is cut out of the object's masks and is never taken as the secondary object.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ditto_core.camera import Intrinsics, lift_pixels, project_points, valid_depth
from ditto_core.recording import Recording
from ditto_core.segment.config import PartConfig, SegmentConfig
from ditto_core.segment.frame_arrays import depth_squared
from ditto_core.segment.track import Track, make_track, subsample

__all__ = [
    "PartSplit",
    "part_votes",
    "part_labels",
    "fill_by_color",
    "fill_nearest",
    "refine_motion",
    "split_parts",
    "apply_split",
    "refine_poses",
    "static_while_moving",
    "StaticInside",
]


@dataclass(frozen=True)
class PartSplit:
    """Result of :func:`split_parts`: frame-0 masks (H, W) bool of the two parts."""

    moving: np.ndarray
    static: np.ndarray
    frames: list[int]  # the test frames


def part_votes(
    points: np.ndarray,
    motions: list[np.ndarray],
    depths: list[np.ndarray],
    hands: list[np.ndarray],
    K: Intrinsics,
    tolerance: float,
    *,
    colors: np.ndarray | None = None,
    images: list[np.ndarray] | None = None,
    color_tolerance: float = 60.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Per point, in how many frames the static and the moving hypothesis agree with the measured depth.

    Args:
        points: (N, 3) metres, frame-0 camera frame.
        motions: per test frame, (4, 4) the moving part's motion from frame 0 (``p_t = M @ p_0``).
        depths: per test frame, (H, W) metres (NaN/0 invalid).
        hands: per test frame, (H, W) bool hand masks (a covered point votes for neither).
        tolerance: metres at 1 m (+ 0.02 m per m^2 of depth).
        colors: optional (N, 3) float colours of the points in frame 0, with ``images`` (per test frame,
            (H, W, 3) float, smoothed the same way): a hypothesis also needs the colour at the point's
            projection within ``color_tolerance`` (RGB distance). Depth alone cannot tell a carcass rail
            flush with the drawer front from the front: moved with the drawer it lands on the moved front's
            plane; its colour does not.

    Returns:
        (static_votes, moving_votes), each (N,) int.
    """
    s_votes = np.zeros(points.shape[0], dtype=np.int64)
    m_votes = np.zeros(points.shape[0], dtype=np.int64)
    imgs: list[np.ndarray | None] = list(images) if images is not None and colors is not None else [None] * len(depths)
    for M, depth, hand, img in zip(motions, depths, hands, imgs, strict=True):
        h, w = depth.shape
        vd = valid_depth(depth)
        for votes, T in ((s_votes, np.eye(4)), (m_votes, M)):
            Q = points @ T[:3, :3].T + T[:3, 3]
            uv = np.round(project_points(Q, K))
            ok = np.isfinite(uv).all(axis=1) & (Q[:, 2] > 0)
            u = np.where(ok, uv[:, 0], -1).astype(np.int64)
            v = np.where(ok, uv[:, 1], -1).astype(np.int64)
            ok &= (u >= 0) & (u < w) & (v >= 0) & (v < h)
            idx = np.nonzero(ok)[0]
            z = depth[v[idx], u[idx]]
            good = vd[v[idx], u[idx]] & ~hand[v[idx], u[idx]]
            with np.errstate(invalid="ignore"):
                good &= np.abs(z - Q[idx, 2]) < tolerance + 0.02 * Q[idx, 2] ** 2
            if img is not None and colors is not None:
                diff = img[v[idx], u[idx]] - colors[idx]
                good &= np.einsum("ij,ij->i", diff, diff) < color_tolerance**2
            votes[idx[good]] += 1
    return s_votes, m_votes


def part_labels(s_votes: np.ndarray, m_votes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(static, moving) (N,) bool labels from :func:`part_votes`; points with no vote get neither.

    A tie is no evidence of motion: a surface the part slides along (the carcass top above a pulled
    drawer) agrees with both hypotheses in every frame, so it is static; the manipulated part is what
    demonstrably moves. Whether a segment has a carcass at all is decided on the strictly static votes
    (:func:`split_parts`): a rigid object sliding along its own surface ties too.
    """
    return (s_votes >= m_votes) & (s_votes > 0), m_votes > s_votes


def _static_consistent(points: np.ndarray, depth: np.ndarray, K: Intrinsics, tolerance: float) -> np.ndarray:
    """(N,) bool: the measured depth at each frame-0 point's own pixel still agrees with it (it did not move)."""
    s, _ = part_votes(points, [np.eye(4)], [depth], [np.zeros(depth.shape, dtype=bool)], K, tolerance)
    return s > 0


def refine_motion(
    points: np.ndarray,
    T_init: np.ndarray,
    depth0: np.ndarray,
    depth: np.ndarray,
    K: Intrinsics,
    tolerance: float,
    rng: np.random.Generator,
    *,
    iterations: int = 8,
    max_points: int = 1500,
    max_target: int = 8000,
) -> tuple[np.ndarray, float]:
    """Re-fit a moving part's motion from frame 0 to the depth of frame t by trimmed point-to-point ICP.

    The per-step flow fit lags behind a part that starts slowly (a few mm per frame look static next
    to the carcass); registering the part's frame-0 points directly against the pixels of frame t
    whose depth changed since frame 0 removes the accumulated lag. ``points`` (N, 3) frame-0 camera
    frame, ``T_init`` (4, 4) the tracked motion. Returns (motion, inlier fraction); the initial
    motion when there is too little changed surface near the part.
    """
    from ditto_core.segment.propagate import _kabsch

    src = points if points.shape[0] <= max_points else points[rng.choice(points.shape[0], max_points, replace=False)]
    h, w = depth.shape
    uv = project_points(src @ T_init[:3, :3].T + T_init[:3, 3], K)
    uv = uv[np.isfinite(uv).all(axis=1)]
    if uv.shape[0] < 20:
        return T_init, 0.0
    pad = 40
    u0, u1 = int(max(uv[:, 0].min() - pad, 0)), int(min(uv[:, 0].max() + pad, w - 1))
    v0, v1 = int(max(uv[:, 1].min() - pad, 0)), int(min(uv[:, 1].max() + pad, h - 1))
    if u1 <= u0 or v1 <= v0:
        return T_init, 0.0
    sl = (slice(v0, v1 + 1), slice(u0, u1 + 1))
    d, d0 = depth[sl], depth0[sl]
    with np.errstate(invalid="ignore"):
        changed = valid_depth(d) & ~(np.abs(d - d0) < tolerance + 0.02 * depth_squared(d))
    vs, us = np.nonzero(changed)
    if us.size < 50:
        return T_init, 0.0
    if us.size > max_target:
        sel = rng.choice(us.size, max_target, replace=False)
        vs, us = vs[sel], us[sel]
    tgt = lift_pixels(np.stack([us + u0, vs + v0], axis=1).astype(np.float64), d[vs, us].astype(np.float64), K)
    # nearest neighbours beyond the trimming threshold are not used: the bounded query skips searching for them
    # (the same neighbours within it); an unbalanced tree builds faster and answers the same
    tree = cKDTree(tgt, balanced_tree=False, compact_nodes=False)
    T = T_init.copy()
    frac = 0.0
    for it in range(iterations):
        thr = 0.04 * (1 - it / iterations) + 0.01 * it / iterations
        Q = src @ T[:3, :3].T + T[:3, 3]
        dist, j = tree.query(Q, k=1, distance_upper_bound=thr)
        keep = dist < thr
        frac = float(keep.mean())
        if keep.sum() < 30:
            return T_init, 0.0
        T = _kabsch(Q[keep][None], tgt[j[keep]][None])[0] @ T
    return T, frac


def split_parts(
    recording: Recording,
    obj: Track,
    cfg: PartConfig | None = None,
) -> PartSplit | None:
    """Test the manipulated object's frame-0 segment for a static part (see the module docstring).

    Returns None when the tracked part did not move far enough or the segment is one rigid object.
    """
    cfg = cfg or PartConfig()
    disp = np.nan_to_num(np.asarray(obj.displacement, dtype=np.float64))
    top = float(disp.max()) if disp.size else 0.0
    if top < cfg.min_motion:
        return None
    # the earliest frames where the part has clearly moved: far enough to tell the hypotheses apart, early
    # enough that the track has not drifted (a rotation error of a degree moves a 40 cm door front by 7 mm)
    cand = [t for t in range(disp.size) if disp[t] >= max(cfg.min_motion, cfg.motion_fraction * top)]
    frames = cand[: cfg.frames]
    K = recording.intrinsics
    depth0 = recording.depth(0)
    vs, us = np.nonzero(obj.mask0 & valid_depth(depth0))
    if us.size < 50:
        return None
    P = lift_pixels(np.stack([us, vs], axis=1).astype(np.float64), depth0[vs, us].astype(np.float64), K)
    depths = [recording.depth(t) for t in frames]
    rng = np.random.default_rng(0)
    motions = []
    for t, d in zip(frames, depths, strict=True):  # the moving hypothesis: the tracked motion, re-fitted to depth
        free = ~_static_consistent(P, d, K, cfg.depth_tolerance)
        motions.append(refine_motion(P[free], obj.poses[t], depth0, d, K, cfg.depth_tolerance, rng)[0])
    images = None
    colors = None
    if cfg.color_tolerance > 0:  # colours smoothed over the texture's grain (sub-pixel motion errors)
        kb = (cfg.color_blur, cfg.color_blur)
        rgb0 = cv2.blur(np.asarray(recording.rgb(0), dtype=np.float32), kb)
        colors = rgb0[vs, us]
        images = [cv2.blur(np.asarray(recording.rgb(t), dtype=np.float32), kb) for t in frames]
    s_votes, m_votes = part_votes(
        P,
        motions,
        depths,
        # no hand masks: the depth-change fallback takes a pulled drawer for an arm, and a point whose depth
        # agrees with a hypothesis is evidence for it whatever covers it
        [np.zeros(depth0.shape, dtype=bool)] * len(frames),
        K,
        cfg.depth_tolerance,
        colors=colors,
        images=images,
        color_tolerance=cfg.color_tolerance,
    )
    static, moving = part_labels(s_votes, m_votes)
    strict = static & (s_votes > m_votes)  # static with evidence against the motion, not only a tie

    def image(sel: np.ndarray) -> np.ndarray:
        m = np.zeros(depth0.shape, dtype=bool)
        m[vs[sel], us[sel]] = True
        return m

    k = np.ones((5, 5), np.uint8)
    area = float(obj.mask0.sum())
    # whether there is a carcass at all: on the strict votes (a rigid object sliding along its own surface,
    # a roll moved along its axis, ties too); scattered static votes (the table seen through a ring's hole,
    # noise) are no carcass
    if strict.mean() < cfg.min_fraction or moving.mean() < cfg.min_fraction:
        return None
    mm = cv2.morphologyEx(image(moving).astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool) & obj.mask0
    ms = cv2.morphologyEx(image(strict).astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool) & obj.mask0 & ~mm
    if ms.sum() < cfg.min_fraction * area or mm.sum() < cfg.min_fraction * area:
        return None
    # the labels: ties are static; pixels that voted for neither (hidden by the arm or the pulled part in
    # every test frame) join the part whose frame-0 colours are clearly theirs, else the nearer part
    ms = cv2.morphologyEx(image(static).astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool) & obj.mask0
    mm = cv2.morphologyEx(image(moving).astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool) & obj.mask0 & ~ms
    mm, ms = fill_by_color(recording.rgb(0), obj.mask0, mm, ms, cfg.fill_color_ratio)
    mm, ms = fill_nearest(obj.mask0, mm, ms)
    return PartSplit(moving=mm, static=ms, frames=frames)


def fill_by_color(
    rgb: np.ndarray, region: np.ndarray, a: np.ndarray, b: np.ndarray, ratio: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Give pixels of ``region`` (H, W) bool in neither ``a`` nor ``b`` to the part whose colours they clearly have.

    Colour models (:class:`~ditto_core.segment.propagate.ColorModel`) of ``rgb`` (H, W, 3) uint8 under
    ``a`` and ``b``; a pixel joins a part when its colour is ``ratio`` times likelier under that part's
    model (a carcass rail the pulled drawer hid in every test frame has the carcass's colour, not the
    front's). The others stay unassigned. ``ratio`` <= 0: nothing is assigned.
    """
    from ditto_core.segment.colors import ColorModel

    rest = region & ~a & ~b
    if ratio <= 0 or not rest.any() or not a.any() or not b.any():
        return a, b
    ca, cb = ColorModel(), ColorModel()
    ca.add(rgb, a)
    cb.add(rgb, b)
    idx = ColorModel.index(rgb[rest])
    la, lb = ca.likelihood(idx), cb.likelihood(idx)
    to_a, to_b = np.zeros_like(rest), np.zeros_like(rest)
    to_a[rest], to_b[rest] = la > ratio * lb, lb > ratio * la
    return a | to_a, b | to_b


def fill_nearest(region: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Give every pixel of ``region`` (H, W) bool in neither ``a`` nor ``b`` to the nearer of the two (image px)."""
    from scipy.ndimage import distance_transform_edt

    rest = region & ~a & ~b
    if not rest.any() or not a.any() or not b.any():
        return a, b
    da = distance_transform_edt(~a)
    db = distance_transform_edt(~b)
    return a | (rest & (da <= db)), b | (rest & (db < da))


def refine_poses(obj: Track, recording: Recording, cfg: PartConfig, rng: np.random.Generator) -> int:
    """Re-fit the moving part's poses (from frame 0) to every frame's depth once it has moved; returns how many.

    Each frame starts from the previous re-fitted pose times the tracked step, so the flow gives the
    motion and the depth removes its lag; frames before the part moved keep their tracked pose.
    """
    depth0 = recording.depth(0)
    K = recording.intrinsics
    new = list(obj.poses)
    count = 0
    for t in range(1, len(obj.poses)):
        step = obj.poses[t] @ np.linalg.inv(obj.poses[t - 1])
        init = step @ new[t - 1]
        if t > 1 and np.allclose(step, np.eye(4), atol=1e-4):  # at rest: the re-fitted pose stays
            new[t] = init
            continue
        moved = float(np.max(np.linalg.norm(obj.sample @ init[:3, :3].T + init[:3, 3] - obj.sample, axis=1)))
        if moved < 2 * cfg.depth_tolerance:
            new[t] = init
            continue
        T, frac = refine_motion(obj.model, init, depth0, recording.depth(t), K, cfg.depth_tolerance, rng)
        new[t] = T if frac >= 0.5 else init
        count += frac >= 0.5
    obj.poses = new
    return count


def apply_split(
    split: PartSplit,
    obj: Track,
    recording: Recording,
    rng: np.random.Generator,
    cfg: SegmentConfig,
) -> Track | None:
    """Re-model ``obj`` from the moving part's pixels; return the carcass track (static, role ``carcass``)."""
    K = recording.intrinsics
    rgb0, depth0 = recording.rgb(0), recording.depth(0)
    vs, us = np.nonzero(split.moving & valid_depth(depth0))
    pts = lift_pixels(np.stack([us, vs], axis=1).astype(np.float64), depth0[vs, us].astype(np.float64), K)
    obj.mask0 = split.moving
    obj.model = subsample(pts, obj.model.shape[0], rng)
    obj.sample = subsample(pts, obj.sample.shape[0], rng)
    carcass = make_track(split.static, rgb0, depth0, K, "auto", rng, cfg)
    if carcass is None:
        return None
    carcass.role = "carcass"
    carcass.poses = [np.eye(4)] * recording.num_frames
    carcass.ref_depth = np.where(split.static, depth0, np.inf).astype(np.float32)
    return carcass


def static_while_moving(
    candidates: np.ndarray, depth: np.ndarray, depth_prev: np.ndarray, M: np.ndarray, K: Intrinsics, tolerance: float
) -> np.ndarray:
    """(H, W) bool pixels of ``candidates`` that show static scenery while the part moves.

    Static: the measured depth is the previous frame's at the same pixel. Not moving: the point taken back
    by the part's step ``M`` ((4, 4), camera frame t-1 -> t, metres) does not land on the previous frame's
    depth. A surface the part slides along agrees with both (a tie: no evidence), and so does everything
    while the part rests (``M`` near the identity). ``tolerance``: metres (+ 0.02 m per m^2 of depth).
    """
    out = np.zeros(candidates.shape, dtype=bool)
    vs, us = np.nonzero(candidates & valid_depth(depth))
    if us.size == 0:
        return out
    z = depth[vs, us].astype(np.float64)
    tol = tolerance + 0.02 * z**2
    zp = depth_prev[vs, us]
    with np.errstate(invalid="ignore"):
        static = np.isfinite(zp) & (np.abs(zp - z) < tol)
    X = lift_pixels(np.stack([us, vs], axis=1).astype(np.float64), z, K)
    Mi = np.linalg.inv(M)
    Xp = X @ Mi[:3, :3].T + Mi[:3, 3]
    uv = np.round(project_points(Xp, K)).astype(int)
    h, w = depth.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    zq = np.full(us.size, np.nan)
    zq[inside] = depth_prev[uv[inside, 1], uv[inside, 0]]
    with np.errstate(invalid="ignore"):
        moving = np.isfinite(zq) & (np.abs(zq - Xp[:, 2]) < tol)
    keep = static & ~moving
    out[vs[keep], us[keep]] = True
    return out


class StaticInside:
    """Pixels of the part's surroundings seen static while the part moved (:func:`static_while_moving`), with
    the depth each showed then and in how many frames: the carcass's inside that a swinging door reveals.

    One frame's verdict can be wrong where the part's surface slides along itself (a drawer's floor revealed at
    frame t was hidden behind the front at t-1, so the step does not explain it, while the floor plane keeps the
    pixel's depth); the inside of a carcass is seen static frame after frame.
    """

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.seen = np.zeros(shape, dtype=bool)  # ever seen static
        self.depth = np.full(shape, np.nan, np.float32)  # metres, the depth when last seen static
        self.count = np.zeros(shape, np.int32)  # in how many frames

    def add(self, static: np.ndarray, depth: np.ndarray) -> None:
        """Record one frame's ``static`` (H, W) bool verdicts with its ``depth`` (H, W) metres."""
        self.seen |= static
        self.depth[static] = depth[static]
        self.count[static] += 1

    def still(self, depth: np.ndarray, tolerance: float, min_count: int = 2) -> np.ndarray:
        """(H, W) bool: seen static in at least ``min_count`` frames and still showing that surface (``depth``
        within ``tolerance`` metres + 0.02 m per m^2 of depth); a part moved over such a pixel later is not."""
        with np.errstate(invalid="ignore"):
            near = np.abs(depth - self.depth) < tolerance + 0.02 * depth_squared(depth)
        return (self.count >= min_count) & near
