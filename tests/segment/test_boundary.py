"""The object mask's outline: object-coloured pixels of the hand's band, depth dropouts filled by colour."""

from __future__ import annotations

import numpy as np

from ditto_core.segment.boundary import fill_dropouts, hand_band
from ditto_core.segment.propagate import ColorModel

SKIN = (222, 173, 143)
BALL = (190, 210, 40)
TABLE = (120, 80, 50)


def _model(color: tuple[int, int, int], seed: int) -> ColorModel:
    rng = np.random.default_rng(seed)
    m = ColorModel()
    m.add(np.clip(np.array(color) + rng.normal(0, 6, (40, 40, 3)), 0, 255).astype(np.uint8), np.ones((40, 40), bool))
    return m


def _scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ball (rows 20-40, cols 20-40) with a finger (cols 40-50) on its right; its last 2 columns in the hand mask."""
    rgb = np.zeros((60, 70, 3), np.uint8)
    rgb[:] = TABLE
    rgb[20:40, 20:40] = BALL
    rgb[15:45, 40:50] = SKIN
    obj = np.zeros((60, 70), bool)
    obj[20:40, 20:38] = True  # the re-fit mask: the dilated hand hull took cols 38-39
    hand = np.zeros_like(obj)
    hand[13:47, 38:52] = True
    return rgb, obj, hand


def test_hand_band_gives_back_object_coloured_outline_pixels_only() -> None:
    rgb, obj, hand = _scene()
    ball, skin = _model(BALL, 0), _model(SKIN, 1)
    got = hand_band(rgb, obj, hand, ball, skin, band=3)
    assert got[20:40, 38:40].all()  # the ball's outline under the hull
    assert not got[:, 40:].any()  # the finger stays hand
    assert not (got & ~hand).any()  # only hand-mask pixels are judged
    # excluded pixels (a finger in front of the surface, by depth) are never given
    ex = np.zeros_like(obj)
    ex[20:30, 38:40] = True
    assert not (hand_band(rgb, obj, hand, ball, skin, band=3, exclude=ex) & ex).any()
    # a hand-coloured object: no colour evidence, nothing given; no object: nothing
    assert not hand_band(rgb, obj, hand, skin, skin).any()
    assert not hand_band(rgb, np.zeros_like(obj), hand, ball, skin).any()
    # farther than the band: a ball pixel 5 px from the mask is not taken with band=3
    rgb2, obj2 = rgb.copy(), obj.copy()
    obj2[:, 34:38] = False
    assert not hand_band(rgb2, obj2, hand, ball, skin, band=3)[20:40, 38:40].any()


def test_fill_dropouts_takes_the_object_side_of_the_ring() -> None:
    rgb = np.zeros((40, 40, 3), np.uint8)
    rgb[:] = TABLE
    rgb[10:30, 10:20] = BALL  # the ball's left half; its right edge column 19 ...
    depth = np.full((40, 40), 0.8, np.float32)
    depth[:, 17:23] = np.nan  # ... lies in a 6 px wide dropout band (ball cols 17-19, table cols 20-22)
    mask = np.zeros((40, 40), bool)
    mask[10:30, 10:17] = True
    ball, table, skin = _model(BALL, 0), _model(TABLE, 2), _model(SKIN, 1)
    got = fill_dropouts(mask, rgb, depth, ball, [skin, table], rings=3)
    assert got[10:30, 10:20].all()  # the ball's depth-less edge joined
    assert not got[:, 20:].any() and not got[:10].any()  # the table's half of the band did not
    # only connected through accepted pixels, at most `rings` px: with one ring only column 17
    one = fill_dropouts(mask, rgb, depth, ball, [skin, table], rings=1)
    assert one[10:30, 17].all() and not one[:, 18:].any()
    # excluded pixels (the hand) never join; valid-depth pixels are not this function's business
    ex = np.zeros_like(mask)
    ex[10:30, 17] = True
    assert not fill_dropouts(mask, rgb, depth, ball, [skin, table], exclude=ex)[:, 17:].any()
    full = fill_dropouts(mask, rgb, np.full_like(depth, 0.8), ball, [table])
    assert (full == mask).all()
