"""fill_pinholes: enclosed holes up to a size become object; openings, notches and the outside stay out."""

from __future__ import annotations

import numpy as np

from ditto_core.segment.propagate import fill_pinholes


def test_fills_small_enclosed_holes_only() -> None:
    m = np.zeros((60, 80), bool)
    m[10:50, 10:70] = True
    m[20, 20] = False  # a 1 px pinhole
    m[30:32, 30:33] = False  # a 6 px hole
    m[20:27, 50:57] = False  # a 49 px opening (a ring's)
    m[40:50, 40:42] = False  # a notch open to the outside (20 px, not enclosed)
    out = fill_pinholes(m, 20)
    assert out[20, 20] and out[30:32, 30:33].all()
    assert not out[20:27, 50:57].any()
    assert not out[40:50, 40:42].any()
    assert not out[:10].any() and not out[:, :10].any()  # nothing outside the object
    assert (out & ~m).sum() == 7
    assert (fill_pinholes(m, 0) == m).all()


def test_region_touching_the_border_is_not_a_hole() -> None:
    m = np.ones((20, 20), bool)
    m[0:3, 5:8] = False  # 9 px cut into the object at the image border: outside, not a hole
    m[19, 0] = False
    out = fill_pinholes(m, 20)
    assert not out[0:3, 5:8].any() and not out[19, 0]
    assert not fill_pinholes(np.zeros((5, 5), bool), 20).any()
