"""Per-segment tracking state and the tracking pass over the video (paper Sec. III-A, "mask propagation").

Every first-frame segment becomes a :class:`Track`: its frame-0 points are the model, moved frame by
frame with the flow's rigid fit (:func:`~ditto_core.segment.propagate.track_step`), with the hand's
distance, the object's displacement/speed and the hand's motion relative to it recorded per frame
(the timing and the choice of the manipulated object read them). The pass over the video that fills
those records is :func:`ditto_core.segment.video_pass.track_video`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ditto_core.camera import Intrinsics, lift_depth, lift_pixels, project_points, valid_depth
from ditto_core.errors import SegmentationFailed
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.propagate import (
    ColorModel,
    box_slices,
    depth_squared,
    depth_valid,
    grow_mask,
    render_points,
    visible_mask,
)

__all__ = [
    "Track",
    "make_track",
    "grow_to_table",
    "subsample",
    "hand_points",
    "held",
    "hand_motion_px",
    "centre",
    "nearest_distance",
    "above_table",
    "object_mask",
    "static_mask",
    "hidden_mask",
    "on_surface",
    "in_front",
    "drop_hand_steps",
    "choose_object",
    "dilate_mask",
    "touching",
]


@dataclass
class Track:
    """One tracked first-frame segment."""

    mask0: np.ndarray
    model: np.ndarray  # (N, 3) first-frame camera points
    sample: np.ndarray  # (S, 3) subset for distances / displacement
    source: str = "auto"  # auto | prompt-object | prompt-secondary | last-frame
    role: str = "segment"  # segment | carcass (the static part of the manipulated object's frame-0 segment)
    poses: list[np.ndarray] = field(default_factory=list)
    inliers: list[int] = field(default_factory=list)
    hand_distance: list[float] = field(default_factory=list)
    hand_motion: list[float] = field(default_factory=list)  # px, hand flow not explained by the object's motion
    speed: list[float] = field(default_factory=list)  # m, largest model-point motion into each frame
    displacement: list[float] = field(default_factory=list)
    vis: np.ndarray | None = None
    ref_depth: np.ndarray | None = None  # (H, W) depth of a static (last-frame) track's pixels
    colors: ColorModel = field(default_factory=ColorModel)
    sil: np.ndarray | None = None  # last rendered silhouette
    carried: list[int] = field(default_factory=list)  # frames whose motion came from the holding hand
    coasting: int = 0  # consecutive frames moved at constant velocity (flow lost)

    def points_at(self, t: int, which: str = "model") -> np.ndarray:
        T = self.poses[t]
        p = self.model if which == "model" else self.sample
        return p @ T[:3, :3].T + T[:3, 3]


@lru_cache(maxsize=16)
def _disc_rectangles(r: int) -> tuple[np.ndarray, ...]:
    """Rectangles whose union is OpenCV's (2r+1)^2 ellipse kernel, one per distinct row half-width ``w``:
    ``2w+1`` wide, as tall as the (contiguous: convex, symmetric) rows at least that wide. OpenCV dilates
    by a rectangle separably, by a disc at the cost of its row count per pixel."""
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)).astype(bool)
    half = np.array([int(np.nonzero(row)[0].max()) - r if row.any() else -1 for row in disc])
    out = []
    for w in sorted({int(x) for x in half if x >= 0}):
        h = int(np.abs(np.nonzero(half >= w)[0] - r).max())
        out.append(cv2.getStructuringElement(cv2.MORPH_RECT, (2 * w + 1, 2 * h + 1)))
    return tuple(out)


@lru_cache(maxsize=16)
def _line_kernels(r: int) -> tuple[tuple[np.ndarray | None, np.ndarray | None], ...]:
    """For :func:`dilate_mask`: per rectangle of :func:`_disc_rectangles` (widths increasing, heights decreasing),
    the horizontal segment that widens the previous rectangle's rows to it and the vertical segment from its
    height down to the next one's (the last: down to 0); None for a zero step."""
    wh = [(k.shape[1] // 2, k.shape[0] // 2) for k in _disc_rectangles(r)]
    out = []
    for i, (w, h) in enumerate(wh):
        dw = w - (wh[i - 1][0] if i else 0)
        dh = h - (wh[i + 1][1] if i + 1 < len(wh) else 0)
        row = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * dw + 1, 1)) if dw > 0 else None
        col = cv2.getStructuringElement(cv2.MORPH_RECT, (1, 2 * dh + 1)) if dh > 0 else None
        out.append((row, col))
    return tuple(out)


def dilate_mask(mask: np.ndarray, r: int) -> np.ndarray:
    """(H, W) bool ``mask`` dilated by a disc of radius ``r`` px (OpenCV's ellipse kernel, pixel for pixel).

    The disc is the union of rectangles (2w_i+1) x (2h_i+1) (:func:`_disc_rectangles`, w increasing, h
    decreasing), and a rectangle dilation is a row then a column dilation; segment dilations add up
    (dilating by a then by b is dilating by a + b) and distribute over unions, so the rows are widened step by step
    (R_i from R_{i-1}) and the columns nested Horner-like, ``col_{h_n}(R_n | col_{h_(n-1)-h_n}(R_(n-1) | ...))``:
    each pixel costs O(r) instead of the rectangles' summed sizes. On the mask's bounding box (+ r) only.
    """
    if r <= 0 or not mask.any():
        return mask
    h, w = mask.shape
    bx, by, bw, bh = cv2.boundingRect(mask.astype(np.uint8))  # dilate only the bounding box (+ r): cheap
    y0, y1 = max(by - r, 0), min(by + bh + r, h)
    x0, x1 = max(bx - r, 0), min(bx + bw + r, w)
    rows = mask[y0:y1, x0:x1].astype(np.uint8)
    acc: np.ndarray | None = None
    for row, col in _line_kernels(r):
        if row is not None:
            rows = np.asarray(cv2.dilate(rows, row, borderValue=0), dtype=np.uint8)
        acc = rows if acc is None else acc | rows
        if col is not None:
            acc = np.asarray(cv2.dilate(acc, col, borderValue=0), dtype=np.uint8)
    out = np.zeros_like(mask, dtype=bool)
    assert acc is not None
    out[y0:y1, x0:x1] = acc.astype(bool)
    return out


def touching(regions: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The 8-connected blobs of ``regions`` (H, W) bool that touch ``mask`` (overlap it or lie next to it)."""
    out = np.zeros(regions.shape, dtype=bool)
    if not regions.any() or not mask.any():
        return out
    x, y, w, h = cv2.boundingRect(regions.astype(np.uint8))  # the regions' bounding box (+ 1 px) only
    sl = (slice(max(y - 1, 0), y + h + 1), slice(max(x - 1, 0), x + w + 1))
    n, lab = cv2.connectedComponents(regions[sl].astype(np.uint8), connectivity=8)
    ring = cv2.dilate(mask[sl].astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    hit = np.unique(lab[ring & regions[sl]])
    out[sl] = np.isin(lab, hit[hit > 0])
    return out


def subsample(p: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return p if p.shape[0] <= n else p[rng.choice(p.shape[0], n, replace=False)]


def grow_to_table(
    mask: np.ndarray, heights: np.ndarray, depth: np.ndarray, cfg: SegmentConfig, fy: float | None = None
) -> np.ndarray:
    """Extend a segment down to its contact with the table (the strip below ``min_height``).

    The growth reaches 8 px, or with ``fy`` (px) 1.5x the image height of that strip on a face turned to
    the camera at the segment's median depth (a sponge's side 50 cm away: 13 px), at most 32 px.
    """
    with np.errstate(invalid="ignore"):
        low = valid_depth(depth) & (heights > cfg.bottom_height)
    r = 8
    z = depth[mask & valid_depth(depth)]
    if fy is not None and z.size:
        r = int(min(max(np.ceil(1.5 * fy * cfg.table.min_height / float(np.median(z))), 8), 32))
    return grow_mask(mask, low, depth, replace(cfg.propagate, grow_radius=r))


def make_track(
    mask: np.ndarray,
    rgb: np.ndarray,
    depth: np.ndarray,
    K: Intrinsics,
    source: str,
    rng: np.random.Generator,
    cfg: SegmentConfig,
) -> Track | None:
    pts, _ = lift_depth(depth, K, mask)
    if pts.shape[0] < 10:
        return None
    colors = ColorModel()
    colors.add(rgb, mask)
    return Track(
        colors=colors,
        mask0=mask,
        model=subsample(pts, cfg.propagate.model_points, rng),
        sample=subsample(pts, 800, rng),
        source=source,
        poses=[np.eye(4)],
        inliers=[0],
        displacement=[0.0],
        speed=[0.0],
        vis=mask.copy(),
        sil=mask.copy(),
    )


def hand_points(hand: np.ndarray, depth: np.ndarray, K: Intrinsics, rng: np.random.Generator) -> np.ndarray:
    pts, _ = lift_depth(depth, K, hand)
    return subsample(pts, 600, rng)


def held(tr: Track, hand: np.ndarray, cfg: SegmentConfig) -> bool:
    """Whether the hand touches the track (last distance) and hides a good part of it."""
    if tr.sil is None or not hand.any() or not tr.hand_distance:
        return False
    d = tr.hand_distance[-1]
    if not np.isfinite(d) or d > cfg.contact_distance:
        return False
    area = float(tr.sil.sum())
    return area > 0 and float((tr.sil & hand).sum()) >= cfg.carry_occlusion * area


def hand_motion_px(
    flow: np.ndarray,
    hand: np.ndarray,
    vis: np.ndarray,
    depth: np.ndarray,
    M: np.ndarray,
    K: Intrinsics,
    rng: np.random.Generator,
    ring: int = 31,
) -> float:
    """Median px of the hand's flow near an object that the object's rigid step ``M`` does not explain.

    Near zero while the hand holds the object (they move as one), large once it lets go and retracts.
    NaN when no hand pixel with depth is near the object.
    """
    if not hand.any() or not vis.any():
        return float("nan")
    near = cv2.dilate(vis.astype(np.uint8), np.ones((ring, ring), np.uint8)).astype(bool)
    vs, us = np.nonzero(hand & near & depth_valid(depth))
    if us.size < 10:
        return float("nan")
    if us.size > 400:
        sel = rng.choice(us.size, 400, replace=False)
        vs, us = vs[sel], us[sel]
    uv = np.stack([us, vs], axis=1).astype(np.float64)
    X = lift_pixels(uv, depth[vs, us], K)
    pred = project_points(X @ M[:3, :3].T + M[:3, 3], K)
    actual = uv + flow[vs, us].astype(np.float64)
    return float(np.nanmedian(np.linalg.norm(actual - pred, axis=1)))


def centre(points: np.ndarray) -> np.ndarray:
    """(3,) median of (N, 3) points, NaN when empty."""
    return np.median(points, axis=0) if points.shape[0] else np.full(3, np.nan)


def nearest_distance(hand_points: np.ndarray, points: np.ndarray) -> float:
    if hand_points.shape[0] == 0 or points.shape[0] == 0:
        return float("nan")
    d, _ = cKDTree(hand_points).query(points, k=1)
    return float(np.min(d))


def above_table(heights: np.ndarray, depth: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        thr = cfg.table.min_height + cfg.table.height_noise * depth_squared(depth)
        return (heights > thr) & (heights < cfg.table.max_height)


def _off_table(
    mask: np.ndarray, sil: np.ndarray, zb: np.ndarray, depth: np.ndarray, heights: np.ndarray, cfg: SegmentConfig
) -> np.ndarray:
    """``mask`` (H, W) bool without its pixels on the table plane (``heights`` (H, W) m at most ``bottom_height``)
    that the rendered surface (``sil``, ``zb``) does not lie on within ``reclaim_tolerance``: there only the tight
    tolerance tells an object's bottom edge from the table; the 2 cm one of :func:`visible_mask` accepts the table
    behind a lifted cube's bottom edge or under a model rendered a few px off (cleanup_box seed 23 demo_0: +500 px of
    table on a 2 700 px cube)."""
    with np.errstate(invalid="ignore"):
        low = mask & ~(heights > cfg.bottom_height)
    if not low.any():
        return mask
    return mask & (~low | on_surface(sil, zb, depth, low, cfg.reclaim_tolerance))


def object_mask(
    tr: Track,
    t: int,
    depth: np.ndarray,
    heights: np.ndarray,
    hand: np.ndarray,
    other: np.ndarray | None,
    K: Intrinsics,
    cfg: SegmentConfig,
    rendered: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Rendered model at frame t, re-fitted to depth: visible pixels plus depth-continuous growth, no hand.

    ``rendered``: the track's model at t as :func:`render_points` gives it (silhouette, z-buffer), when the
    caller has it already; rendered here otherwise."""
    if t == 0:
        return tr.mask0 & ~hand
    sil, zb = rendered or render_points(tr.points_at(t), K, cfg.propagate.splat_close)
    vis = _off_table(visible_mask(sil, zb, depth, hand, cfg.propagate), sil, zb, depth, heights, cfg)
    region = above_table(heights, depth, cfg) & ~hand
    if other is not None:
        region &= ~other
    return grow_mask(vis, region, depth, cfg.propagate) & ~hand


def static_mask(tr: Track, depth: np.ndarray, exclude: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """A static object's mask: its reference pixels where the depth still agrees (not occluded)."""
    ref = tr.mask0
    z = tr.ref_depth if tr.ref_depth is not None else np.full(depth.shape, np.inf, dtype=np.float32)
    return visible_mask(ref, z, depth, exclude, cfg.propagate) | (ref & ~depth_valid(depth) & ~exclude)


def on_surface(
    sil: np.ndarray, zbuf: np.ndarray, depth: np.ndarray, within: np.ndarray, tolerance: float
) -> np.ndarray:
    """(H, W) bool pixels of ``within`` where the measured depth lies on the rendered surface (``zbuf``).

    ``tolerance``: metres at 0 m depth, + 0.01 m per m^2 (sensor noise grows with depth).
    """
    out = np.zeros(sil.shape, dtype=bool)
    sl = box_slices(sil)  # the silhouette's box: every pixel of the result lies in it
    if sl is None:
        return out
    d = depth[sl]
    with np.errstate(invalid="ignore"):
        near = np.abs(d - zbuf[sl]) < tolerance + 0.01 * depth_squared(depth)[sl]
        out[sl] = sil[sl] & within[sl] & depth_valid(depth)[sl] & near
    return out


def in_front(sil: np.ndarray, zbuf: np.ndarray, depth: np.ndarray, within: np.ndarray, margin: float) -> np.ndarray:
    """(H, W) bool pixels of ``within`` inside the rendered silhouette whose measured depth is in front of it.

    In front: closer than the rendered surface ``zbuf`` by more than ``margin`` metres (+ 0.01 m per m^2
    of depth); something covers the object there (a finger).
    """
    out = np.zeros(sil.shape, dtype=bool)
    sl = box_slices(sil)  # the silhouette's box: every pixel of the result lies in it
    if sl is None:
        return out
    d = depth[sl]
    with np.errstate(invalid="ignore"):
        out[sl] = (
            sil[sl] & within[sl] & depth_valid(depth)[sl] & (d < zbuf[sl] - margin - 0.01 * depth_squared(depth)[sl])
        )
    return out


def hidden_mask(
    tr: Track,
    t_good: int,
    points_good: np.ndarray,
    t: int,
    hand: np.ndarray,
    K: Intrinsics,
    cfg: SegmentConfig,
    *,
    held: bool = False,
    depth: np.ndarray | None = None,
    heights: np.ndarray | None = None,
) -> np.ndarray | None:
    """The last visible object pixels (``points_good`` (N, 3), camera frame of ``t_good``) moved to frame t.

    The track's motion from ``t_good`` to ``t`` (carried with the hand while held) moves the points; their
    splat is the mask. None when the hand does not cover at least ``hidden_behind_hand`` of it (then the
    object is not hidden by the hand but lost or out of view, and an empty mask is the honest answer),
    unless ``held`` (frame t lies between grasp and release: the object is in the hand, whatever the
    hand mask covers). With ``depth`` (H, W) metres of frame t, pixels where the measured surface lies
    clearly behind the moved object (background seen where the object would be) are left out: the
    object cannot be there, something in front of it (the fist) can. With ``heights`` (H, W) m above the table
    too, pixels on the table plane (within ``bottom_height``) are left out unless the moved surface lies on them
    within ``reclaim_tolerance`` (as in :func:`object_mask`: the table behind a lifted ball's moved outline).
    """
    if points_good.shape[0] == 0:
        return None
    M = tr.poses[t] @ np.linalg.inv(tr.poses[t_good])
    sil, zb = render_points(points_good @ M[:3, :3].T + M[:3, 3], K, cfg.propagate.splat_close)
    if depth is not None:
        with np.errstate(invalid="ignore"):
            tol = cfg.propagate.depth_tolerance + 0.02 * depth_squared(depth)
            behind = depth_valid(depth) & (depth > zb + tol)
        sil = sil & ~behind
        if heights is not None:
            sil = _off_table(sil, sil, zb, depth, heights, cfg)
    area = float(sil.sum())
    if area == 0 or (not held and float((sil & hand).sum()) < cfg.hidden_behind_hand * area):
        return None
    return sil


def drop_hand_steps(tr: Track, after: int) -> list[int]:
    """Undo the steps after frame ``after`` (the release) that came from the holding hand; returns them.

    Once released, the object no longer moves with the hand: a step fitted on hand pixels there is the
    hand leaving (a charger in its socket stays when the fist opens), so the object rests instead.
    """
    dropped = [t for t in tr.carried if t > after]
    if not dropped:
        return []
    new = list(tr.poses[: after + 1])
    for t in range(after + 1, len(tr.poses)):
        step = tr.poses[t] @ np.linalg.inv(tr.poses[t - 1])
        new.append(new[-1] if t in dropped else step @ new[-1])
    tr.poses = new
    return dropped


def choose_object(tracks: list[Track], cfg: SegmentConfig, warnings: list[str]) -> int:
    """The prompted object, else the touched segment that moved the most, else the most moved one."""
    for i, tr in enumerate(tracks):
        if tr.source == "prompt-object":
            return i
    cands = [i for i, tr in enumerate(tracks) if tr.source != "prompt-secondary"]
    if not cands:
        raise SegmentationFailed("only a secondary object was prompted and nothing else stands on the table")
    moved = {i: max(tracks[i].displacement) for i in cands}
    touched = {i: np.nanmin(np.asarray(tracks[i].hand_distance + [np.inf])) for i in cands}
    ok = [i for i in cands if touched[i] < cfg.contact_distance and moved[i] >= cfg.min_motion]
    if ok:
        return max(ok, key=lambda i: moved[i])
    movers = [i for i in cands if moved[i] >= cfg.min_motion]
    if movers:
        warnings.append("no moving segment was touched by a detected hand; took the one that moved most")
        return max(movers, key=lambda i: moved[i])
    warnings.append("no segment moved; took the one the hand came closest to (or the largest)")
    return min(cands, key=lambda i: (touched[i], -tracks[i].mask0.sum()))
