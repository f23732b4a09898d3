"""Colour models of the hand and the objects: smoothed RGB histograms, and the per-pixel hand-vs-object tests
(veto a tracked pixel that looks like the hand, reclaim object-coloured pixels a hand mask swallowed).
"""

from __future__ import annotations

import cv2
import numpy as np

from ditto_core.segment.frame_arrays import box_slices

__all__ = ["ColorModel", "color_veto", "color_reclaim"]


class ColorModel:
    """A smoothed 16x16x16 RGB histogram: ``likelihood(rgb)`` per pixel, for hand-vs-object decisions.

    Depth cannot separate fingers from the object surface they touch; their colours usually can.
    """

    BINS = 16

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS**3, dtype=np.float64)
        self._cache: np.ndarray | None = None  # the normalised table of the current counts

    @staticmethod
    def index(rgb: np.ndarray) -> np.ndarray:
        q = (np.asarray(rgb, dtype=np.uint16) >> 4).astype(np.int64)
        return (q[..., 0] << 8) | (q[..., 1] << 4) | q[..., 2]

    def add(self, rgb: np.ndarray, mask: np.ndarray, weight: float = 1.0) -> None:
        """Accumulate the colours of ``rgb[mask]``."""
        if mask.any():
            self.counts += weight * np.bincount(self.index(rgb[mask]), minlength=self.BINS**3)
            self._cache = None

    @property
    def total(self) -> float:
        return float(self.counts.sum())

    def likelihood(self, idx: np.ndarray) -> np.ndarray:
        """Probability of each colour bin index (Laplace-smoothed, blurred over neighbouring bins)."""
        return self._table()[idx]

    def _table(self) -> np.ndarray:
        if self._cache is None:
            self._cache = self._compute_table()
        return self._cache

    def _compute_table(self) -> np.ndarray:
        c = self.counts.reshape(self.BINS, self.BINS, self.BINS)
        blurred = c.copy()
        for ax in range(3):  # a 1-2-1 blur along each colour axis (lighting changes shift bins)
            blurred = 0.5 * blurred + 0.25 * (np.roll(blurred, 1, ax) + np.roll(blurred, -1, ax))
        p = blurred.ravel() + 0.5
        return p / p.sum()


def color_veto(rgb: np.ndarray, mask: np.ndarray, own: ColorModel, other: ColorModel, ratio: float = 2.0) -> np.ndarray:
    """(H, W) bool pixels of ``mask`` whose colour is ``ratio`` times likelier under ``other`` than ``own``."""
    out = np.zeros(mask.shape, dtype=bool)
    sl = box_slices(mask) if other.total >= 50 and own.total >= 50 else None
    if sl is None:
        return out
    m = mask[sl]  # the mask's box: the same pixels, in the same (row-major) order
    idx = ColorModel.index(rgb[sl][m])
    out[sl][m] = other.likelihood(idx) > ratio * own.likelihood(idx)
    return out


def color_reclaim(
    rgb: np.ndarray,
    candidates: np.ndarray,
    own: ColorModel,
    other: ColorModel,
    *,
    ratio: float = 4.0,
    min_area: int = 20,
) -> np.ndarray:
    """(H, W) bool pixels of ``candidates`` that are clearly ``own``-coloured, in blobs of ``min_area`` px or more.

    The object pixels a (dilated) hand mask swallowed: a yellow ball showing between the fingers, the
    part of a mug outside the fist. A pixel counts when its colour is ``ratio`` times likelier under
    ``own`` (the object's frame-0 colours) than under ``other`` (the hand's); a 3x3 opening and the
    minimal blob size drop isolated pixels of a hand-coloured object. Empty when either model is still
    nearly empty (< 50 samples).
    """
    out = np.zeros(candidates.shape, dtype=bool)
    if other.total < 50 or own.total < 50:
        return out
    x, y, w, h = cv2.boundingRect(candidates.astype(np.uint8))  # work on the candidates' bounding box only
    if w == 0 or h == 0:
        return out
    sl = (slice(max(y - 1, 0), y + h + 1), slice(max(x - 1, 0), x + w + 1))
    m = color_veto(rgb[sl], candidates[sl], other, own, ratio)
    if not m.any():
        return out
    m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = np.zeros(n, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_area
    out[sl] = keep[lab]
    return out
