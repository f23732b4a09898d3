"""The capped tight crop of large objects (``context_cap``, docs/core.md "Extraction time"): it covers a's box and
b's re-centred box with the capped margin, and leaves small objects' crops as they were."""

from __future__ import annotations

import numpy as np

from ditto_core.tracking import _tight_crops


def _box(h: int, w: int, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


def test_a_large_box_gets_the_union_of_both_boxes_plus_the_cap() -> None:
    # a: 200 x 100 box; b: the same object 30 px right and turned taller (100 x 160), centroid 30 px right
    a = _box(480, 640, 200, 150, 400, 250)
    b = _box(480, 640, 280, 120, 380, 280)
    (x0, y0, x1, y1), (bx, by), s = _tight_crops(a, b, 16, 128, 4, None)
    assert (x0, y0, x1, y1) == (100, 50, 500, 350)  # half the box (100 px) on every side
    (x0, y0, x1, y1), (bx, by), s = _tight_crops(a, b, 16, 128, 4, 48)
    # b's box moved back by the centroid shift (30, 0) is x 250-350, y 120-280: the union is x 200-400, y 120-280
    assert (x0, y0, x1, y1) == (152, 72, 448, 328)
    assert (bx, by) == (x0 + 30, y0)
    assert s == 1
    # both masks lie inside their crops
    assert a[y0:y1, x0:x1].sum() == a.sum()
    assert b[by : by + (y1 - y0), bx : bx + (x1 - x0)].sum() == b.sum()


def test_small_boxes_and_small_savings_keep_the_usual_crop() -> None:
    a = _box(480, 640, 300, 200, 360, 240)  # 60 x 40: half side 30 < cap
    b = _box(480, 640, 310, 200, 370, 240)
    assert _tight_crops(a, b, 16, 128, 4, 48) == _tight_crops(a, b, 16, 128, 4, None)
    # half side 50 > cap 48, but the capped crop would be nearly as large (a few pixels): kept as it was
    a = _box(480, 640, 300, 200, 400, 280)
    assert _tight_crops(a, a, 16, 128, 4, 48) == _tight_crops(a, a, 16, 128, 4, None)


def test_the_upscaling_factor_stops_once_the_box_nearly_reaches_the_target() -> None:
    # side 115 px: 1x already gives 90 % of the 128 px target, so it is not doubled; 40 px: 3x (120 px) suffices
    for side, factor in ((115, 1), (100, 2), (40, 3), (30, 4), (20, 4)):
        a = _box(480, 640, 300, 200, 300 + side, 200 + side // 2)
        assert _tight_crops(a, a, 16, 128, 4, 48)[2] == factor, side
