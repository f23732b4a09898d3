"""``track.dilate_mask``: the disc dilation by a union of rectangles is OpenCV's ellipse dilation, pixel for pixel."""

from __future__ import annotations

import cv2
import numpy as np

from ditto_core.segment.track import _disc_rectangles, dilate_mask


def test_rectangles_cover_exactly_the_ellipse_kernel() -> None:
    for r in (1, 2, 6, 7, 12, 25, 40):
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)).astype(bool)
        union = np.zeros_like(disc)
        for k in _disc_rectangles(r):
            kh, kw = k.shape
            union[r - kh // 2 : r + kh // 2 + 1, r - kw // 2 : r + kw // 2 + 1] = True
        assert np.array_equal(union, disc), r


def test_dilate_mask_equals_the_ellipse_dilation() -> None:
    rng = np.random.default_rng(3)
    for r in (1, 2, 3, 6, 12, 25, 40):
        for _ in range(5):
            m = np.zeros((120, 160), dtype=bool)
            m[rng.integers(0, 120, 30), rng.integers(0, 160, 30)] = True  # scattered pixels, some at the border
            m[0, rng.integers(0, 160)] = True
            m[rng.integers(30, 90) : rng.integers(90, 119), 100:130] = True
            k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
            ref = cv2.dilate(m.astype(np.uint8), k, borderValue=0).astype(bool)
            out = dilate_mask(m, r)
            assert out.dtype == bool and np.array_equal(out, ref)
    empty = np.zeros((10, 10), dtype=bool)
    assert not dilate_mask(empty, 5).any()
