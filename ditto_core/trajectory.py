"""Demonstration trajectory extraction (paper Sec. III-A, "Object Pose Extraction" and "Hand Position Extraction").

Sample T frames evenly between ``t_start`` and ``t_stop`` (bad frames replaced by the next good one, the
paper's manual discard step); for each consecutive pair, correspondences inside the object mask (DIS flow by
default, RAFT's role in the paper) are lifted to 3D with the depth images and a RANSAC + SVD rigid fit gives
the camera-frame motion ``M_t`` with ``p(t+1) = M_t p(t)``; chaining gives ``T_cam_object``. The object frame
has its origin at the object's point centroid in the first sampled frame and the camera's orientation. The
hand position is the hand-mask centre at ``t_start``, lifted with depth and expressed in the object frame.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ditto_core.camera import Intrinsics, lift_depth, lift_pixels
from ditto_core.correspondence.base import CorrespondenceMethod, Correspondences
from ditto_core.documents import IntrinsicsDoc, StepMetrics, TrajDocument, as_nested
from ditto_core.errors import InvalidConfig, InvalidRecording, TrackingFailed
from ditto_core.recording import MaskKind, Recording, TimeSteps
from ditto_core.rigid import RigidFit, fit_rigid_ransac, refine_icp

__all__ = [
    "ExtractConfig",
    "Progress",
    "sample_frames",
    "lift_correspondences",
    "depth_at",
    "hand_position",
    "estimate_motion",
    "fill_outside",
    "extract_trajectory",
]

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class ExtractConfig:
    """Options of :func:`extract_trajectory` (defaults follow the paper and its code)."""

    # T, the number of sampled frames between t_start and t_stop (the paper uses 11).
    frames: int = 11
    # Correspondence method spec within the demonstration (ditto_core.correspondence.get_method); DIS flow
    # plays RAFT's role (high recall under hand occlusion, small motions between sampled frames).
    method: str = "dis"
    # Extra options for the method (fields of its config dataclass).
    method_options: Mapping[str, Any] = field(default_factory=dict)
    # The hand-free start image used for warping (the dataset's frame 0).
    start_frame: int = 0
    # RANSAC inlier threshold in metres (5 mm in the paper's code) and its most hypotheses.
    ransac_threshold: float = 0.005
    ransac_iterations: int = 1000
    # At most this many correspondences (seeded subset) go into the rigid fit; None = all.
    max_correspondences: int | None = 20000
    # A step with fewer inliers, or a lower inlier ratio, is flagged weak (warning, kept, never replaced).
    min_inliers: int = 100
    min_inlier_ratio: float = 0.25
    # Correspondences are computed on crops around the object mask's box plus this margin (pixels, at least
    # this or half the box size), which makes dense flow ~5x faster; None = whole images.
    crop_margin: int | None = 96
    # With object masks on both frames (mask_images), the crops are tight instead: the object box plus
    # max(crop_margin_tight, half the box) pixels, b's crop centred on b's mask, and a small object is upscaled
    # by an integer factor (at most max_upscale) until its box side reaches crop_target pixels. DIS works on
    # 8-12 px patches at half resolution: on the rendered benchmark at 320x240 (objects of 25-40 px) the plain
    # 96 px margin left fast steps with no consistent flow at all ("0 correspondences").
    crop_margin_tight: int = 16
    crop_target: int = 128
    max_upscale: int = 4
    # A step that fails or is weak is re-estimated through the recording's intermediate frames (split in two,
    # recursively, down to consecutive frames): fast motions and momentary occlusions between sampled frames.
    subdivide: bool = True
    # An object showing fewer pixels than this (hidden in the hand) is tracked together with the hand mask
    # of the same frame (the grasping hand moves rigidly with the object between t_start and t_stop), with a
    # warning; 0 disables this.
    min_object_pixels: int = 40
    # Replace everything outside the object masks of both frames by the object's mean colour before computing
    # correspondences. Dense flow then follows the (small) object instead of the static background: on the
    # synthetic test sequence DIS's median error for 24 px object motion drops from ~25 px to 0.15 px.
    mask_images: bool = True
    # Optional point-to-point ICP (open3d) on the masked object clouds after RANSAC.
    icp_refine: bool = False
    icp_max_distance: float = 0.01
    # Largest half-size (pixels) of the window grown around the hand-mask centre until depth is valid.
    hand_max_window: int = 40
    # What a step whose rigid fit fails entirely does: "raise" TrackingFailed (default) or "identity"
    # (identity motion, flagged weak, with a warning).
    on_failure: Literal["raise", "identity"] = "raise"
    seed: int = 0

    def __post_init__(self) -> None:
        if int(self.frames) != self.frames or self.frames < 2:
            raise InvalidConfig(f"frames must be an integer >= 2, got {self.frames!r}")
        if not self.ransac_threshold > 0:
            raise InvalidConfig(f"ransac_threshold must be > 0 metres, got {self.ransac_threshold!r}")
        if self.on_failure not in ("raise", "identity"):
            raise InvalidConfig(f"on_failure must be 'raise' or 'identity', got {self.on_failure!r}")
        if self.crop_margin is not None and self.crop_margin < 0:
            raise InvalidConfig(f"crop_margin must be None or >= 0 pixels, got {self.crop_margin!r}")
        if self.crop_margin_tight < 0 or self.crop_target < 0:
            raise InvalidConfig("crop_margin_tight and crop_target must be >= 0 pixels")
        if int(self.max_upscale) != self.max_upscale or self.max_upscale < 1:
            raise InvalidConfig(f"max_upscale must be an integer >= 1, got {self.max_upscale!r}")

    def to_dict(self) -> dict[str, object]:
        d = dataclasses.asdict(self)
        d["method_options"] = dict(self.method_options)
        return d


def sample_frames(
    num_frames: int, time_steps: TimeSteps, count: int, bad_frames: Sequence[int] = ()
) -> tuple[list[int], list[str]]:
    """The T sampled frame indices and warnings.

    ``count`` frames evenly spaced (rounded) between ``t_start`` (default 0) and ``t_stop`` (default the last
    frame); then the dataset's ``redirect_to_other_step``; then each bad frame is replaced by the next good,
    unused frame after it (or, at the end, the previous one). Frames are strictly increasing.

    Raises:
        InvalidRecording: the time steps are out of range or fewer than 2 good frames remain.
    """
    t0 = 0 if time_steps.t_start is None else int(time_steps.t_start)
    t1 = num_frames - 1 if time_steps.t_stop is None else int(time_steps.t_stop)
    if not 0 <= t0 <= t1 < num_frames:
        raise InvalidRecording(f"t_start={t0}, t_stop={t1} are not a valid range for {num_frames} frames")
    bad = {int(b) for b in bad_frames}
    warns: list[str] = []
    base = [int(round(x)) for x in np.linspace(t0, t1, count)]
    redirected = [int(time_steps.redirect.get(f, f)) for f in base]
    out: list[int] = []
    for f in redirected:
        g = f
        while g <= t1 and (g in bad or (out and g <= out[-1])):
            g += 1
        if g > t1:
            g = f
            while g >= t0 and (g in bad or (out and g <= out[-1])):
                g -= 1
            if g < t0 or (out and g <= out[-1]):
                warns.append(f"sampled frame {f} dropped: no good frame left between t_start={t0} and t_stop={t1}")
                continue
        if g != f:
            reason = "bad" if f in bad else "already used"
            warns.append(f"sampled frame {f} is {reason}; using frame {g} instead")
        out.append(g)
    if len(out) < 2:
        raise InvalidRecording(
            f"fewer than 2 good frames between t_start={t0} and t_stop={t1} (bad frames: {sorted(bad)})"
        )
    if len(out) < count:
        warns.append(f"only {len(out)} of {count} frames could be sampled")
    return out, warns


def depth_at(depth: np.ndarray, uv: np.ndarray, *, max_step: float = 0.01) -> np.ndarray:
    """Depth (N,) at sub-pixel positions (u, v): bilinear between the 4 neighbouring pixels when all are valid
    and within ``max_step`` metres of each other (one surface), else the nearest pixel's; NaN outside.

    Bilinear matters on slanted surfaces, where the nearest pixel's depth is off by up to half a pixel's slope.
    """
    h, w = depth.shape
    u = np.asarray(uv[:, 0], dtype=np.float64)
    v = np.asarray(uv[:, 1], dtype=np.float64)
    z = np.full(u.shape[0], np.nan)
    ui, vi = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
    near = (ui >= 0) & (ui < w) & (vi >= 0) & (vi < h)
    z[near] = depth[vi[near], ui[near]]
    u0, v0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
    inside = (u0 >= 0) & (u0 < w - 1) & (v0 >= 0) & (v0 < h - 1)
    idx = np.flatnonzero(inside)
    if idx.size:
        a0, b0 = u0[idx], v0[idx]
        z00, z10 = depth[b0, a0], depth[b0, a0 + 1]
        z01, z11 = depth[b0 + 1, a0], depth[b0 + 1, a0 + 1]
        q = np.stack([z00, z10, z01, z11], axis=1).astype(np.float64)
        with np.errstate(invalid="ignore"):
            ok = np.all(np.isfinite(q), axis=1) & (q.max(axis=1) - q.min(axis=1) < max_step)
        fu, fv = (u - u0)[idx], (v - v0)[idx]
        bil = (z00 * (1 - fu) + z10 * fu) * (1 - fv) + (z01 * (1 - fu) + z11 * fu) * fv
        z[idx[ok]] = bil[ok]
    return z


def lift_correspondences(
    corr: Correspondences, depth_a: np.ndarray, depth_b: np.ndarray, K_a: Intrinsics, K_b: Intrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """Lift matched pixels with their images' depth (nearest pixel) to two (N, 3) camera-frame point sets
    (metres); pairs with invalid depth on either side are NaN rows."""
    pa = lift_pixels(corr.points_a, depth_at(depth_a, corr.points_a), K_a)
    pb = lift_pixels(corr.points_b, depth_at(depth_b, corr.points_b), K_b)
    bad = ~(np.all(np.isfinite(pa), axis=1) & np.all(np.isfinite(pb), axis=1))
    pa[bad] = np.nan
    pb[bad] = np.nan
    return pa, pb


def hand_position(
    hand_mask: np.ndarray, depth: np.ndarray, K: Intrinsics, *, max_window: int = 40
) -> tuple[np.ndarray | None, int]:
    """The hand position (3,) metres in the camera frame, and the window half-size used.

    The centre of the hand mask (mean pixel) is lifted with depth; while no valid depth lies in the square
    window around it, the window grows by one pixel (as in the paper's code). Only hand-mask pixels count, so
    a growing window does not pick up the object or the table. ``(None, -1)`` when none is found.
    """
    vs, us = np.nonzero(hand_mask)
    if vs.size == 0:
        return None, -1
    uc, vc = int(round(us.mean())), int(round(vs.mean()))
    h, w = depth.shape
    valid = np.isfinite(depth) & (depth > 0) & hand_mask
    for r in range(max_window + 1):
        v0, v1, u0, u1 = max(0, vc - r), min(h, vc + r + 1), max(0, uc - r), min(w, uc + r + 1)
        win = valid[v0:v1, u0:u1]
        if win.any():
            vv, uu = np.nonzero(win)
            uv = np.stack([uu + u0, vv + v0], axis=1)
            pts = lift_pixels(uv, depth[vv + v0, uu + u0], K)
            return np.nanmean(pts, axis=0), r
    return None, -1


def _crop_box(mask: np.ndarray, margin: int | None) -> tuple[int, int, int, int]:
    h, w = mask.shape
    if margin is None:
        return 0, 0, w, h
    vs, us = np.nonzero(mask)
    bw, bh = int(us.max() - us.min() + 1), int(vs.max() - vs.min() + 1)
    m = max(int(margin), bw // 2, bh // 2)
    return (
        max(0, int(us.min()) - m),
        max(0, int(vs.min()) - m),
        min(w, int(us.max()) + m + 1),
        min(h, int(vs.max()) + m + 1),
    )


def fill_outside(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Copy of (H, W, 3) ``image`` with the pixels outside ``mask`` set to the mean colour inside it."""
    out = image.copy()
    if mask.any():
        out[~mask] = image[mask].mean(axis=0).astype(image.dtype)
    return out


def _tight_crops(
    mask_a: np.ndarray, mask_b: np.ndarray, margin: int, target: int, max_upscale: int
) -> tuple[tuple[int, int, int, int], tuple[int, int], int]:
    """a's crop box (x0, y0, x1, y1) around its mask, b's crop origin (same size, centred on b's mask by the
    mask-centroid shift) and the integer upscaling factor."""
    h, w = mask_a.shape
    va, ua = np.nonzero(mask_a)
    vb, ub = np.nonzero(mask_b)
    bw, bh = int(ua.max() - ua.min() + 1), int(va.max() - va.min() + 1)
    m = max(int(margin), max(bw, bh) // 2)
    x0, y0 = max(0, int(ua.min()) - m), max(0, int(va.min()) - m)
    x1, y1 = min(w, int(ua.max()) + m + 1), min(h, int(va.max()) + m + 1)
    bx = int(np.clip(x0 + round(ub.mean() - ua.mean()), 0, w - (x1 - x0)))
    by = int(np.clip(y0 + round(vb.mean() - va.mean()), 0, h - (y1 - y0)))
    scale = int(np.clip(np.ceil(target / max(bw, bh)), 1, max(1, max_upscale))) if target > 0 else 1
    return (x0, y0, x1, y1), (bx, by), scale


def _correspond_tight(
    method: CorrespondenceMethod,
    rgb_a: np.ndarray,
    mask_a: np.ndarray,
    rgb_b: np.ndarray,
    mask_b: np.ndarray,
    margin: int,
    target: int,
    max_upscale: int,
) -> Correspondences:
    """Correspondences on tight, re-centred, upscaled crops of the mask-filled images (full-image pixels).

    With an upscaling factor s only the correspondences of crop pixels on every s-th row and column are kept
    (one per original pixel, so inlier counts stay comparable); their positions are mapped back exactly."""
    import cv2

    (x0, y0, x1, y1), (bx, by), s = _tight_crops(mask_a, mask_b, margin, target, max_upscale)
    cw, ch = x1 - x0, y1 - y0
    A = rgb_a[y0:y1, x0:x1]
    B = rgb_b[by : by + ch, bx : bx + cw]
    M = mask_a[y0:y1, x0:x1]
    if s > 1:
        size = (cw * s, ch * s)
        A = cv2.resize(A, size, interpolation=cv2.INTER_CUBIC)
        B = cv2.resize(B, size, interpolation=cv2.INTER_CUBIC)
        # source pixels at the centres of the original pixels only: crop pixel s*i + (s-1)/2 -> original i
        grid = np.zeros((ch * s, cw * s), dtype=bool)
        grid[s // 2 :: s, s // 2 :: s] = True
        M = np.repeat(np.repeat(M, s, axis=0), s, axis=1) & grid
    c = method(np.ascontiguousarray(A), np.ascontiguousarray(B), M)
    scale = float(s)
    return Correspondences(
        (c.points_a + 0.5) / scale - 0.5 + np.array([x0, y0], dtype=np.float64),
        (c.points_b + 0.5) / scale - 0.5 + np.array([bx, by], dtype=np.float64),
        c.confidence,
    )


def estimate_motion(
    method: CorrespondenceMethod,
    rgb_a: np.ndarray,
    depth_a: np.ndarray,
    mask_a: np.ndarray,
    rgb_b: np.ndarray,
    depth_b: np.ndarray,
    K_a: Intrinsics,
    K_b: Intrinsics,
    *,
    mask_b: np.ndarray | None = None,
    threshold: float = 0.005,
    iterations: int = 1000,
    max_correspondences: int | None = 20000,
    crop_margin: int | None = None,
    tight_margin: int | None = None,
    crop_target: int = 0,
    max_upscale: int = 1,
    seed: int = 0,
) -> tuple[RigidFit, int, dict[str, float], np.ndarray]:
    """The rigid motion of the masked object from image a to image b (both camera frames).

    ``mask_b`` (optional, the object mask in image b): when given, both images are filled outside their masks
    (:func:`fill_outside`) before the correspondences are computed, and with ``crop_margin`` b's crop is
    centred on b's mask (same size as a's crop around a's mask). With ``mask_b`` and ``tight_margin`` the
    crops are tight instead (box + max(tight_margin, half the box)) and upscaled by an integer factor until the
    object's box side reaches ``crop_target`` pixels (at most ``max_upscale``).

    Returns:
        (fit, number of lifted pairs, timings {"correspondences", "fit"} in seconds, (N, 2) inlier pixels in b).
        ``fit.T_b_a`` maps camera-a points of the object to camera b.

    Raises:
        TrackingFailed: fewer than 3 lifted pairs or no rigid motion with 3 inliers.
    """
    t0 = time.perf_counter()
    use_b = mask_b is not None and mask_b.shape == rgb_b.shape[:2] and bool(mask_b.any())
    if use_b:
        assert mask_b is not None
        rgb_a = fill_outside(rgb_a, mask_a)
        rgb_b = fill_outside(rgb_b, mask_b)
    if use_b and tight_margin is not None and rgb_a.shape == rgb_b.shape:
        assert mask_b is not None
        corr = _correspond_tight(method, rgb_a, mask_a, rgb_b, mask_b, tight_margin, crop_target, max_upscale)
    elif crop_margin is not None and rgb_a.shape == rgb_b.shape:
        x0, y0, x1, y1 = _crop_box(mask_a, crop_margin)
        bx, by = x0, y0
        if use_b:
            # Centre b's window on b's mask so that large motions between sampled frames (100+ px on the
            # benchmark) become small residual flow: a re-detection crop, as the paper does with CNOS.
            assert mask_b is not None
            va, ua = np.nonzero(mask_a)
            vb, ub = np.nonzero(mask_b)
            h, w = mask_b.shape
            bx = int(np.clip(x0 + round(ub.mean() - ua.mean()), 0, w - (x1 - x0)))
            by = int(np.clip(y0 + round(vb.mean() - va.mean()), 0, h - (y1 - y0)))
        corr = method(rgb_a[y0:y1, x0:x1], rgb_b[by : by + (y1 - y0), bx : bx + (x1 - x0)], mask_a[y0:y1, x0:x1])
        corr = Correspondences(
            corr.points_a + np.array([x0, y0], dtype=np.float64),
            corr.points_b + np.array([bx, by], dtype=np.float64),
            corr.confidence,
        )
    else:
        corr = method(rgb_a, rgb_b, mask_a)
    t1 = time.perf_counter()
    if max_correspondences is not None and len(corr) > max_correspondences:
        keep = np.random.default_rng(seed).choice(len(corr), size=max_correspondences, replace=False)
        corr = corr.subset(np.sort(keep))
    pa, pb = lift_correspondences(corr, depth_a, depth_b, K_a, K_b)
    n_valid = int(np.count_nonzero(np.isfinite(pa[:, 0])))
    if n_valid < 3:
        raise TrackingFailed(f"only {n_valid} correspondences with valid depth on both sides ({len(corr)} matched)")
    fit = fit_rigid_ransac(pa, pb, threshold=threshold, max_iterations=iterations, seed=seed)
    t2 = time.perf_counter()
    return fit, n_valid, {"correspondences": t1 - t0, "fit": t2 - t1}, corr.points_b[fit.inliers]


def _tracking_mask(recording: Recording, i: int, min_pixels: int) -> tuple[np.ndarray | None, bool]:
    """The mask to track at frame i and whether it includes the hand: the object mask, or, when the object
    shows fewer than ``min_pixels`` pixels and a hand mask exists, the object and the hand holding it."""
    m = recording.mask(MaskKind.OBJECT, i)
    n = 0 if m is None else int(m.sum())
    if min_pixels > 0 and n < min_pixels:
        h = recording.mask(MaskKind.HAND, i)
        if h is not None and h.any():
            return (h if m is None else (m | h)), True
    return (m if n > 0 else None), False


def _has_object(recording: Recording, i: int, min_pixels: int = 0) -> bool:
    return _tracking_mask(recording, i, min_pixels)[0] is not None


def _sample_with_masks(
    recording: Recording, count: int, bad_frames: Sequence[int], min_pixels: int = 0
) -> tuple[list[int], list[str]]:
    """:func:`sample_frames`, with frames whose object mask is missing or empty (the object hidden, e.g. by the
    hand) skipped like bad frames, each with a warning. When no sampled frame has a mask at all, the frames are
    returned as they are (the missing mask is then reported by name)."""
    bad = {int(b) for b in bad_frames}
    frames, warns = sample_frames(recording.num_frames, recording.time_steps, count, sorted(bad))
    if not any(_has_object(recording, f, min_pixels) for f in frames):
        return frames, warns
    hidden: set[int] = set()
    for _ in range(recording.num_frames):
        empty = [f for f in frames if not _has_object(recording, f, min_pixels)]
        if not empty:
            break
        hidden.update(empty)
        frames, warns = sample_frames(recording.num_frames, recording.time_steps, count, sorted(bad | hidden))
    notes = [f"frame {f} has no object mask (is the object hidden?); skipped like a bad frame" for f in sorted(hidden)]
    return frames, notes + warns


def _resolve_method(spec: str, options: Mapping[str, Any]) -> CorrespondenceMethod:
    from ditto_core.correspondence import get_method

    return get_method(spec, **dict(options))


def extract_trajectory(
    recording: Recording,
    config: ExtractConfig | None = None,
    *,
    bad_frames: Sequence[int] = (),
    progress: Progress | None = None,
    matcher: CorrespondenceMethod | None = None,
) -> TrajDocument:
    """Extract the object trajectory of a demonstration (paper Sec. III-A).

    Args:
        recording: the demonstration; needs object masks on the sampled frames (all but the last), and
            optionally a hand mask at the first sampled frame and a secondary mask at ``start_frame``.
        config: options (:class:`ExtractConfig`).
        bad_frames: frame indices to skip (the next good frame is used instead).
        progress: ``(fraction, stage)`` callback.
        matcher: a correspondence method instance to use instead of ``config.method`` (e.g. in tests).

    Returns:
        The TRAJ document (:class:`~ditto_core.documents.TrajDocument`).

    Raises:
        InvalidRecording: bad time steps, too few good frames, a missing or empty object mask.
        TrackingFailed: a step could not be estimated at all (with ``on_failure="raise"``).
    """
    cfg = config or ExtractConfig()
    t_begin = time.perf_counter()
    report = progress or (lambda f, s: None)
    report(0.0, "sampling frames")
    frames, warns = _sample_with_masks(recording, cfg.frames, bad_frames, cfg.min_object_pixels)
    method = matcher if matcher is not None else _resolve_method(cfg.method, cfg.method_options)
    method_name = getattr(method, "name", cfg.method) if matcher is not None else cfg.method
    K = recording.intrinsics
    timings = {"load": 0.0, "correspondences": 0.0, "fit": 0.0}

    def load(i: int) -> tuple[np.ndarray, np.ndarray]:
        t = time.perf_counter()
        out = recording.rgb(i), recording.depth(i)
        timings["load"] += time.perf_counter() - t
        return out

    # Object frame: origin at the object's point centroid at frames[0], camera orientation.
    rgb_a, depth_a = load(frames[0])
    mask0 = recording.mask(MaskKind.OBJECT, frames[0])
    if (mask0 is None or not mask0.any()) and _tracking_mask(recording, frames[0], cfg.min_object_pixels)[0] is None:
        mask0 = recording.require_mask(MaskKind.OBJECT, frames[0])  # raises, naming the missing mask
    pts0, _ = lift_depth(depth_a, K, mask0) if mask0 is not None else (np.zeros((0, 3)), None)
    if pts0.shape[0] < max(1, cfg.min_object_pixels):
        m_track, _ = _tracking_mask(recording, frames[0], cfg.min_object_pixels)
        if m_track is not None:
            pts_t, _ = lift_depth(depth_a, K, m_track)
            if pts_t.shape[0] > pts0.shape[0]:
                warns.append(
                    f"the object is nearly hidden at frame {frames[0]}: the object frame's origin is the centroid "
                    "of the object and the hand holding it"
                )
                pts0 = pts_t
    if pts0.shape[0] == 0:
        raise InvalidRecording(f"{recording.source}: no valid depth inside the object mask of frame {frames[0]}")
    T0 = np.eye(4)
    T0[:3, 3] = pts0.mean(axis=0)

    motions: list[np.ndarray] = []
    steps: list[StepMetrics] = []
    poses = [T0]
    n_steps = len(frames) - 1
    cache: dict[int, tuple[np.ndarray, np.ndarray]] = {frames[0]: (rgb_a, depth_a)}

    def frame(i: int) -> tuple[np.ndarray, np.ndarray]:
        if i not in cache:
            if len(cache) > 8:
                cache.clear()
            cache[i] = load(i)
        return cache[i]

    proxied: set[int] = set()

    def object_mask(i: int, with_hand: bool = False) -> np.ndarray | None:
        m, hand = _tracking_mask(recording, i, cfg.min_object_pixels)
        if with_hand and not hand:
            h = recording.mask(MaskKind.HAND, i)
            if h is not None and h.any():
                m, hand = (h if m is None else (m | h)), True
        if hand:
            proxied.add(i)
        return m

    def pair_masks(fa: int, fb: int, with_hand: bool = False) -> tuple[np.ndarray | None, np.ndarray | None]:
        # both frames tracked the same way: the object alone, or the object with the hand holding it
        ha = _tracking_mask(recording, fa, cfg.min_object_pixels)[1]
        hb = _tracking_mask(recording, fb, cfg.min_object_pixels)[1]
        use = with_hand or ha or hb
        return object_mask(fa, use), object_mask(fb, use)

    def can_add_hand(fa: int, fb: int) -> bool:
        if cfg.min_object_pixels <= 0:
            return False
        ha, hb = recording.mask(MaskKind.HAND, fa), recording.mask(MaskKind.HAND, fb)
        return ha is not None and hb is not None and bool(ha.any()) and bool(hb.any())

    def direct(fa: int, fb: int, seed: int, with_hand: bool = False) -> tuple[np.ndarray, StepMetrics] | str:
        """One step estimated directly: (motion, metrics), or the reason it failed."""
        mask_a, mask_b = pair_masks(fa, fb, with_hand)
        if mask_a is None:
            return f"no object mask at frame {fa}"
        (ra, da), (rb, db) = frame(fa), frame(fb)
        mask_b = mask_b if cfg.mask_images else None
        try:
            fit, n_corr, tt, _ = estimate_motion(
                method, ra, da, mask_a, rb, db, K, K,
                mask_b=mask_b,
                threshold=cfg.ransac_threshold,
                iterations=cfg.ransac_iterations,
                max_correspondences=cfg.max_correspondences,
                crop_margin=cfg.crop_margin,
                tight_margin=cfg.crop_margin_tight if cfg.crop_margin is not None else None,
                crop_target=cfg.crop_target,
                max_upscale=cfg.max_upscale,
                seed=seed,
            )  # fmt: skip
        except TrackingFailed as exc:
            return str(exc)
        timings["correspondences"] += tt["correspondences"]
        timings["fit"] += tt["fit"]
        M = fit.T_b_a
        if cfg.icp_refine:
            mb = pair_masks(fa, fb)[1]
            if mb is not None:
                src, _ = lift_depth(da, K, mask_a)
                dst, _ = lift_depth(db, K, mb)
                M = refine_icp(src, dst, M, max_distance=cfg.icp_max_distance).T_b_a
        ratio = fit.num_inliers / max(1, n_corr)
        weak = fit.num_inliers < cfg.min_inliers or ratio < cfg.min_inlier_ratio
        return M, StepMetrics(
            correspondences=n_corr, inliers=fit.num_inliers, inlier_ratio=ratio, rmse=fit.rmse, weak=weak
        )

    def middle(fa: int, fb: int) -> int | None:
        """An intermediate frame with an object mask, as close to the middle as possible."""
        mid = (fa + fb) // 2
        for d in range(fb - fa):
            for g in (mid - d, mid + d):
                if fa < g < fb and g not in bad_set and object_mask(g) is not None:
                    return g
        return None

    def tracked(fa: int, fb: int, seed: int, depth: int, hand: bool) -> tuple[np.ndarray, StepMetrics] | str:
        """The step, re-estimated through intermediate frames when the direct estimate fails or is weak."""
        res = direct(fa, fb, seed, hand)
        if not isinstance(res, str) and not res[1].weak:
            return res
        g = middle(fa, fb) if cfg.subdivide and depth < 6 else None
        if g is None:
            return res
        r1 = tracked(fa, g, seed + 1000 * (depth + 1), depth + 1, hand)
        r2 = tracked(g, fb, seed + 2000 * (depth + 1), depth + 1, hand) if not isinstance(r1, str) else r1
        if isinstance(r1, str) or isinstance(r2, str):
            return res
        (M1, s1), (M2, s2) = r1, r2
        sub = StepMetrics(
            correspondences=min(s1.correspondences, s2.correspondences),
            inliers=min(s1.inliers, s2.inliers),
            inlier_ratio=min(s1.inlier_ratio, s2.inlier_ratio),
            rmse=max(s1.rmse, s2.rmse),
            weak=s1.weak or s2.weak,
            via=[*s1.via, g, *s2.via],
        )
        if isinstance(res, str) or not sub.weak or sub.inlier_ratio > res[1].inlier_ratio:
            return M2 @ M1, sub
        return res

    def step(fa: int, fb: int, seed: int) -> tuple[np.ndarray, StepMetrics] | str:
        before = set(proxied)
        res = tracked(fa, fb, seed, 0, False)
        if (isinstance(res, str) or res[1].weak) and can_add_hand(fa, fb):
            # a small or mostly hidden object: track it together with the hand holding it
            kept = set(proxied)
            res_h = tracked(fa, fb, seed, 0, True)
            better = not isinstance(res_h, str) and (
                isinstance(res, str) or not res_h[1].weak or res_h[1].inliers > res[1].inliers
            )
            if better:
                return res_h
            proxied.intersection_update(kept)
        elif isinstance(res, str):
            proxied.intersection_update(before)
        return res

    bad_set = {int(b) for b in bad_frames}
    for k in range(n_steps):
        fa, fb = frames[k], frames[k + 1]
        report(0.05 + 0.9 * k / n_steps, f"step {k + 1}/{n_steps}: frames {fa} -> {fb}")
        if object_mask(fa) is None:
            recording.require_mask(MaskKind.OBJECT, fa)
        res = step(fa, fb, cfg.seed + k)
        if isinstance(res, str):
            msg = f"step {k} (frames {fa} -> {fb}): {res}"
            hint = (
                "the object may be hidden or moving too fast there; check its masks on these frames, "
                f"or mark frame {fb} bad to skip it"
            )
            if cfg.on_failure == "raise":
                raise TrackingFailed(f"{recording.source}: {msg}; {hint}")
            warns.append(f"{msg}; motion set to identity and flagged weak (on_failure='identity')")
            M = np.eye(4)
            motions.append(M)
            steps.append(StepMetrics(correspondences=0, inliers=0, inlier_ratio=0.0, rmse=0.0, weak=True))
            poses.append(M @ poses[-1])
            continue
        M, st = res
        if st.via:
            warns.append(f"step {k} (frames {fa} -> {fb}) was tracked through frames {st.via}")
        if st.weak:
            warns.append(
                f"step {k} (frames {fa} -> {fb}) is weak: {st.inliers} inliers of {st.correspondences} "
                f"(ratio {st.inlier_ratio:.2f}; minimum {cfg.min_inliers} and {cfg.min_inlier_ratio:.2f}); "
                f"check the object masks there or mark frame {fb} bad"
            )
        motions.append(M)
        steps.append(st)
        poses.append(M @ poses[-1])

    if proxied:
        warns.append(
            f"the object shows fewer than {cfg.min_object_pixels} pixels at frames {sorted(proxied)} (hidden by the "
            "hand?): tracked together with the hand holding it there"
        )

    # Hand position at t_start (the first sampled frame), in the object frame.
    report(0.96, "hand position")
    hand_in_object: list[float] | None = None
    hand_frame: int | None = None
    hand_mask = recording.mask(MaskKind.HAND, frames[0])
    if hand_mask is None or not hand_mask.any():
        warns.append(f"no hand mask at frame {frames[0]}: hand position unknown")
    else:
        p, _ = hand_position(hand_mask, recording.depth(frames[0]), K, max_window=cfg.hand_max_window)
        if p is None:
            warns.append(f"no valid depth near the hand-mask centre at frame {frames[0]}: hand position unknown")
        else:
            hand_in_object = [float(x) for x in (p - T0[:3, 3])]
            hand_frame = frames[0]

    sec = recording.mask(MaskKind.SECONDARY, cfg.start_frame) if cfg.start_frame < recording.num_frames else None
    has_secondary = sec is not None and bool(sec.any())
    start_obj = recording.mask(MaskKind.OBJECT, cfg.start_frame) if cfg.start_frame < recording.num_frames else None
    if start_obj is None or not start_obj.any():
        warns.append(f"no object mask at the start frame {cfg.start_frame}: warping will need one")
    timings["total"] = time.perf_counter() - t_begin
    report(1.0, "done")
    return TrajDocument(
        episode=recording.source,
        frames=frames,
        start_frame=cfg.start_frame,
        T_cam_object=[as_nested(T) for T in poses],
        motions=[as_nested(M) for M in motions],
        hand_in_object=hand_in_object,
        hand_frame=hand_frame,
        has_secondary=has_secondary,
        inliers=[s.inliers for s in steps],
        inlier_ratio=[s.inlier_ratio for s in steps],
        rmse=[s.rmse for s in steps],
        steps=steps,
        method=method_name,
        config=cfg.to_dict(),
        intrinsics=IntrinsicsDoc(**K.to_dict()),  # type: ignore[arg-type]
        bad_frames=sorted({int(b) for b in bad_frames}),
        warnings=warns,
        timings=timings,
    )
