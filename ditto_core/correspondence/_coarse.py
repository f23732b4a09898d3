"""Object-centred coarse initialisation of a dense flow (internal, used by DIS).

DIS's coarsest pyramid level (1/16 of a 640-px image) cannot follow a small object that moves further than
about its own size between two frames: the flow there is dominated by the static background and the object's
pixels come back with a near-zero flow that the forward-backward check rejects (Table I(a): 0 correspondences
on ~15 % of the within-demo pairs, all with object shifts of 60-170 px). This module estimates the object's
image translation from ``mask_a`` alone (never from a target mask): normalised cross-correlation of a's object
region, widened by a context ring (the grasping hand moves with the object and gives the template structure),
over a search window of image b at reduced resolution. DIS then runs against image b moved back by that
shift, so it only has a small residual to find (``DisFlow._calc_shifted``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["CoarseShift", "estimate_object_shift"]

_PEAKS = 3  # NCC peaks returned, best first (non-maximum suppressed over half the template size)


@dataclass(frozen=True)
class CoarseShift:
    """An object translation estimate: ``shift`` (2,) (du, dv) px of image a -> b, its NCC ``score`` and the
    NCC ``zero_score`` of the unshifted template (both in [-1, 1]); ``others``: the next best distinct
    peaks as (shift, score), best first."""

    shift: np.ndarray
    score: float
    zero_score: float
    others: tuple[tuple[np.ndarray, float], ...] = ()


def estimate_object_shift(
    gray_a: np.ndarray,
    gray_b: np.ndarray,
    mask_a: np.ndarray,
    *,
    context_px: int,
    search_px: int,
    scale: float,
) -> CoarseShift | None:
    """Translation of ``mask_a``'s region from a to b by masked NCC template matching.

    Args:
        gray_a, gray_b: (H, W) uint8 grey images of the same size.
        mask_a: (H, W) bool object region in a.
        context_px: the template is ``mask_a`` dilated by this many pixels.
        search_px: search radius around the unshifted position, full-resolution pixels.
        scale: resolution of the search (0.5 = half size).

    Returns:
        The best shift (full-resolution px) or None when the template or the window is degenerate.
    """
    k = 2 * int(context_px) + 1
    region = cv2.dilate(mask_a.astype(np.uint8), np.ones((k, k), np.uint8))
    x, y, w, h = cv2.boundingRect(region)
    if w == 0 or h == 0:
        return None
    small_a = cv2.resize(gray_a, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    small_b = cv2.resize(gray_b, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    small_m = cv2.resize(region, (small_a.shape[1], small_a.shape[0]), interpolation=cv2.INTER_NEAREST)
    x0, y0 = int(x * scale), int(y * scale)
    x1, y1 = max(x0 + 2, int(np.ceil((x + w) * scale))), max(y0 + 2, int(np.ceil((y + h) * scale)))
    x1, y1 = min(x1, small_a.shape[1]), min(y1, small_a.shape[0])
    tpl, tmask = small_a[y0:y1, x0:x1], small_m[y0:y1, x0:x1] * 255
    if tpl.shape[0] < 2 or tpl.shape[1] < 2 or tpl[tmask > 0].std() < 1.0:
        return None
    s = int(round(search_px * scale))
    bx0, by0 = max(0, x0 - s), max(0, y0 - s)
    bx1, by1 = min(small_b.shape[1], x1 + s), min(small_b.shape[0], y1 + s)
    window = small_b[by0:by1, bx0:bx1]
    if window.shape[0] < tpl.shape[0] or window.shape[1] < tpl.shape[1]:
        return None
    ncc = cv2.matchTemplate(window, tpl, cv2.TM_CCOEFF_NORMED, mask=tmask)
    ncc[~np.isfinite(ncc)] = -1.0
    zero = float(ncc[y0 - by0, x0 - bx0])
    peaks: list[tuple[np.ndarray, float]] = []
    ry, rx = max(1, tpl.shape[0] // 2), max(1, tpl.shape[1] // 2)
    for _ in range(_PEAKS):
        _, best, _, (bu, bv) = cv2.minMaxLoc(ncc)
        if best <= -1.0:
            break
        peaks.append((np.array([(bu + bx0 - x0) / scale, (bv + by0 - y0) / scale]), float(best)))
        ncc[max(0, bv - ry) : bv + ry + 1, max(0, bu - rx) : bu + rx + 1] = -1.0
    if not peaks:
        return None
    return CoarseShift(shift=peaks[0][0], score=peaks[0][1], zero_score=zero, others=tuple(peaks[1:]))
