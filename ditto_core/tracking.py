"""One step of object tracking (paper Sec. III-A): masked correspondences between two RGB-D frames, lifted with
depth, and the rigid motion of the object from a RANSAC + SVD fit (``ditto_core.rigid``).

The correspondences are computed on crops around the object (tight, re-centred on b's mask and upscaled for small
objects when both masks are known), with everything outside both masks filled with the object's mean colour.
"""

from __future__ import annotations

import time

import numpy as np

from ditto_core.camera import Intrinsics, lift_pixels, mask_bounds
from ditto_core.correspondence.base import CorrespondenceMethod, Correspondences
from ditto_core.errors import TrackingFailed
from ditto_core.rigid import RigidFit, fit_rigid_ransac

__all__ = ["depth_at", "lift_correspondences", "fill_outside", "estimate_motion"]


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
        # all four valid and within max_step (element-wise max/min: the same values as a row reduction)
        hi = np.maximum(np.maximum(z00, z10), np.maximum(z01, z11)).astype(np.float64)
        lo = np.minimum(np.minimum(z00, z10), np.minimum(z01, z11)).astype(np.float64)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(hi) & np.isfinite(lo) & (hi - lo < max_step)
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


def _crop_box(mask: np.ndarray, margin: int | None) -> tuple[int, int, int, int]:
    h, w = mask.shape
    box = mask_bounds(mask)
    if margin is None or box is None:
        return 0, 0, w, h
    x0, y0, x1, y1 = box
    m = max(int(margin), (x1 - x0) // 2, (y1 - y0) // 2)
    return max(0, x0 - m), max(0, y0 - m), min(w, x1 + m), min(h, y1 + m)


def mean_colour(image: np.ndarray, mask: np.ndarray) -> np.ndarray | None:
    """(3,) mean colour (image dtype, truncated) of (H, W, 3) ``image`` inside ``mask``; None when it is empty.

    Only the mask's box is read. A uint8 image's channel sums are integers: OpenCV's masked mean times the
    pixel count, rounded, gives them exactly, and that sum over the count is ``image[mask].mean(axis=0)``'s
    value (numpy sums the same integers exactly in float64), without gathering the pixels."""
    import cv2

    box = mask_bounds(mask)
    if box is None:
        return None
    x0, y0, x1, y1 = box
    im, m = image[y0:y1, x0:x1], mask[y0:y1, x0:x1]
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        return im[m].mean(axis=0).astype(image.dtype)
    m8 = np.ascontiguousarray(m, dtype=bool).view(np.uint8)
    n = cv2.countNonZero(m8)
    sums = np.rint(np.array(cv2.mean(np.ascontiguousarray(im), m8)[:3]) * n)
    return (sums / n).astype(image.dtype)


def fill_outside(image: np.ndarray, mask: np.ndarray, colour: np.ndarray | None = None) -> np.ndarray:
    """Copy of (H, W, 3) ``image`` with the pixels outside ``mask`` set to ``colour`` (default: the mean colour
    inside ``mask``, :func:`mean_colour`; the image unchanged when the mask is empty)."""
    import cv2

    if colour is None:
        colour = mean_colour(image, mask)
    if colour is None:
        return image.copy()
    out = np.empty_like(image)
    out[:] = np.asarray(colour, dtype=image.dtype)
    cv2.copyTo(image, np.asarray(mask, dtype=bool).view(np.uint8), out)  # the object's own pixels
    return out


def _centroid(mask: np.ndarray) -> tuple[float, float]:
    """Mean pixel (u, v) of a non-empty (H, W) bool mask, read on its box only (integer sums, so exactly
    ``np.nonzero(mask)``'s means)."""
    x0, y0, x1, y1 = mask_bounds(mask) or (0, 0, mask.shape[1], mask.shape[0])
    vs, us = np.nonzero(mask[y0:y1, x0:x1])
    n = len(us)
    return (int(us.sum()) + n * x0) / n, (int(vs.sum()) + n * y0) / n


def _centroid_shift(mask_a: np.ndarray, mask_b: np.ndarray) -> tuple[int, int]:
    """The rounded (du, dv) pixel shift from a's mask centroid to b's (both non-empty (H, W) bool masks)."""
    (ua, va), (ub, vb) = _centroid(mask_a), _centroid(mask_b)
    return round(ub - ua), round(vb - va)


def _shifted_origin(box: tuple[int, int, int, int], shift: tuple[int, int], shape: tuple[int, ...]) -> tuple[int, int]:
    """Origin (x, y) of ``box`` (x0, y0, x1, y1) moved by ``shift`` (du, dv) and clipped so that a window of the
    box's size stays inside an image of ``shape`` (H, W, ...)."""
    x0, y0, x1, y1 = box
    h, w = shape[:2]
    return int(np.clip(x0 + shift[0], 0, w - (x1 - x0))), int(np.clip(y0 + shift[1], 0, h - (y1 - y0)))


# A capped crop (``context_cap``) replaces the usual one only when it has at most this share of its pixels.
_CAP_AREA = 0.75
# The upscaling factor is lowered by one when the box side then still reaches this share of ``target``.
_TARGET_SLACK = 0.8


def _tight_crops(
    mask_a: np.ndarray,
    mask_b: np.ndarray,
    margin: int,
    target: int,
    max_upscale: int,
    context_cap: int | None = None,
) -> tuple[tuple[int, int, int, int], tuple[int, int], int]:
    """a's crop box (x0, y0, x1, y1) around its mask (its box plus max(margin, half the box side)), b's crop
    origin (same size, centred on b's mask by the mask-centroid shift) and the integer upscaling factor.

    With ``context_cap`` (pixels) and a box whose half side exceeds it, the crop is instead the union of a's box
    and b's box moved back by the centroid shift, widened by max(margin, context_cap): after re-centring only
    the residual motion and the change of the silhouette (b's box) need room, not half of a large box. It is
    used only when it has at most ``_CAP_AREA`` of the usual crop's pixels."""
    h, w = mask_a.shape
    dx, dy = _centroid_shift(mask_a, mask_b)
    ax0, ay0, ax1, ay1 = mask_bounds(mask_a) or (0, 0, 1, 1)
    bw, bh = ax1 - ax0, ay1 - ay0
    m = max(int(margin), max(bw, bh) // 2)
    x0, y0, x1, y1 = max(0, ax0 - m), max(0, ay0 - m), min(w, ax1 + m), min(h, ay1 + m)
    if context_cap is not None and m > max(int(margin), int(context_cap)):
        c = max(int(margin), int(context_cap))
        bx0, by0, bx1, by1 = mask_bounds(mask_b) or (ax0 + dx, ay0 + dy, ax1 + dx, ay1 + dy)
        ux0, uy0 = max(0, min(ax0, bx0 - dx) - c), max(0, min(ay0, by0 - dy) - c)
        ux1, uy1 = min(w, max(ax1, bx1 - dx) + c), min(h, max(ay1, by1 - dy) + c)
        # only where it saves: a crop a few pixels off the usual one changes nothing but DIS's grid alignment
        if (ux1 - ux0) * (uy1 - uy0) <= _CAP_AREA * (x1 - x0) * (y1 - y0):
            x0, y0, x1, y1 = ux0, uy0, ux1, uy1
    bx, by = _shifted_origin((x0, y0, x1, y1), (dx, dy), mask_a.shape)
    scale = int(np.clip(np.ceil(target / max(bw, bh)), 1, max(1, max_upscale))) if target > 0 else 1
    # one factor less when that already reaches _TARGET_SLACK of the target: a 115 px box is not doubled for 128
    if scale > 1 and (scale - 1) * max(bw, bh) >= _TARGET_SLACK * target:
        scale -= 1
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
    context_cap: int | None = None,
) -> Correspondences:
    """Correspondences on tight, re-centred, upscaled crops of the images, filled outside the masks with the
    object's mean colour (:func:`fill_outside`; full-image pixels).

    With an upscaling factor s only the correspondences of crop pixels on every s-th row and column are kept
    (one per original pixel, so inlier counts stay comparable); their positions are mapped back exactly."""
    import cv2

    (x0, y0, x1, y1), (bx, by), s = _tight_crops(mask_a, mask_b, margin, target, max_upscale, context_cap)
    cw, ch = x1 - x0, y1 - y0
    M = mask_a[y0:y1, x0:x1]
    # filled outside the masks with the object's mean colour: on the crops only (the same pixels as filling
    # the whole images first)
    A = fill_outside(rgb_a[y0:y1, x0:x1], M, mean_colour(rgb_a, mask_a))
    B = fill_outside(rgb_b[by : by + ch, bx : bx + cw], mask_b[by : by + ch, bx : bx + cw], mean_colour(rgb_b, mask_b))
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


def _correspond_crop(
    method: CorrespondenceMethod,
    rgb_a: np.ndarray,
    mask_a: np.ndarray,
    rgb_b: np.ndarray,
    mask_b: np.ndarray | None,
    crop_margin: int | None,
) -> Correspondences:
    """Correspondences on a's crop around its mask (``crop_margin``; None or different image sizes: the whole
    images) and b's crop of the same size, re-centred on ``mask_b`` when given (full-image pixels)."""
    if crop_margin is None or rgb_a.shape != rgb_b.shape:
        return method(rgb_a, rgb_b, mask_a)
    x0, y0, x1, y1 = _crop_box(mask_a, crop_margin)
    bx, by = x0, y0
    if mask_b is not None:
        # Centre b's window on b's mask so that large motions between sampled frames (100+ px on the
        # benchmark) become small residual flow: a re-detection crop, as the paper does with CNOS.
        bx, by = _shifted_origin((x0, y0, x1, y1), _centroid_shift(mask_a, mask_b), mask_b.shape)
    corr = method(rgb_a[y0:y1, x0:x1], rgb_b[by : by + (y1 - y0), bx : bx + (x1 - x0)], mask_a[y0:y1, x0:x1])
    return Correspondences(
        corr.points_a + np.array([x0, y0], dtype=np.float64),
        corr.points_b + np.array([bx, by], dtype=np.float64),
        corr.confidence,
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
    context_cap: int | None = None,
    seed: int = 0,
) -> tuple[RigidFit, int, dict[str, float], np.ndarray]:
    """The rigid motion of the masked object from image a to image b (both camera frames).

    ``mask_b`` (optional, the object mask in image b): when given, both images are filled outside their masks
    (:func:`fill_outside`) before the correspondences are computed, and with ``crop_margin`` b's crop is
    centred on b's mask (same size as a's crop around a's mask). With ``mask_b`` and ``tight_margin`` the
    crops are tight instead (box + max(tight_margin, half the box)) and
    upscaled by an integer factor until the object's box side reaches ``crop_target`` pixels (at most
    ``max_upscale``); ``context_cap`` bounds that margin on large boxes (see :func:`_tight_crops`).

    Returns:
        (fit, number of lifted pairs, timings {"correspondences", "fit"} in seconds, (N, 2) inlier pixels in b).
        ``fit.T_b_a`` maps camera-a points of the object to camera b.

    Raises:
        TrackingFailed: fewer than 3 lifted pairs or no rigid motion with 3 inliers.
    """
    t0 = time.perf_counter()
    use_b = mask_b is not None and mask_b.shape == rgb_b.shape[:2] and bool(mask_b.any())
    if use_b and tight_margin is not None and rgb_a.shape == rgb_b.shape:
        assert mask_b is not None
        corr = _correspond_tight(
            method, rgb_a, mask_a, rgb_b, mask_b, tight_margin, crop_target, max_upscale, context_cap
        )
    else:
        if use_b:
            assert mask_b is not None
            rgb_a = fill_outside(rgb_a, mask_a)
            rgb_b = fill_outside(rgb_b, mask_b)
        corr = _correspond_crop(method, rgb_a, mask_a, rgb_b, mask_b if use_b else None, crop_margin)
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
