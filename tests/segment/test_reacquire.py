"""A dropped object re-acquired after the release: the track's leftover on the fingers that let go is not the
object; the object is found by its clear colour off the static scenery and grown over its ambiguous faces."""

from __future__ import annotations

import numpy as np

from ditto_core.segment.colors import ColorModel
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.frame_masks import reacquire

RED, BLUE, BROWN, WHITE = (200, 30, 30), (30, 30, 200), (140, 90, 40), (235, 235, 235)


def _model(*colors: tuple[int, int, int]) -> ColorModel:
    m = ColorModel()
    for c in colors:
        m.add(np.full((10, 10, 3), c, np.uint8), np.ones((10, 10), bool))
    return m


def test_a_dropped_cube_is_reacquired_and_the_fingers_are_not_it() -> None:
    h, w = 60, 80
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:] = BROWN  # the table
    depth = np.full((h, w), 0.6, np.float32)
    heights = np.zeros((h, w), np.float32)
    hand = np.zeros((h, w), bool)
    hand[0:16, 30:50] = True  # the hand that let go
    rgb[0:19, 30:50] = BLUE
    heights[0:19, 30:50] = 0.1
    om = np.zeros((h, w), bool)
    om[16:19, 35:45] = True  # what the track still renders where the hand let go: fingers the hand mask missed
    cube = np.zeros((h, w), bool)
    cube[35:51, 30:46] = True  # the cube fell into the box: one red corner, a table-brown and a white face
    heights[cube] = 0.03
    rgb[35:41, 30:36] = RED
    rgb[44:51, 30:46] = WHITE
    static = np.zeros((h, w), bool)
    static[20:31, 60:76] = True  # a larger red patch of the scenery at frame 0's depth
    rgb[static], heights[static] = RED, 0.05
    sec = np.zeros((h, w), bool)
    sec[35:51, 46:52] = True  # the box's wall next to the cube, table-brown, new surface: another segment's
    heights[sec] = 0.03
    none = np.zeros((h, w), bool)  # static: at frame 0's depth, away from the frame-0 object (none here)
    out = reacquire(
        om,
        rgb,
        depth,
        heights,
        hand,
        static,
        none,
        sec,
        _model(RED, BROWN, WHITE),
        _model(BLUE),
        _model(BROWN),
        SegmentConfig(),
    )
    assert not (out & om).any()  # the fingers left
    assert not (out & static).any()  # the larger red blob of the static scenery is not picked
    np.testing.assert_array_equal(out, cube)  # the corner grew over the faces the colour tests leave open


def test_nothing_clearly_of_the_objects_colour_leaves_only_the_fingers_out() -> None:
    h, w = 40, 40
    rgb = np.full((h, w, 3), BROWN, np.uint8)
    depth = np.full((h, w), 0.6, np.float32)
    heights = np.full((h, w), 0.03, np.float32)
    hand = np.zeros((h, w), bool)
    hand[0:10] = True
    om = np.zeros((h, w), bool)
    om[10:12, 5:15] = True  # touches the hand
    om[30:35, 30:35] = True  # does not: kept
    none = np.zeros((h, w), bool)
    out = reacquire(
        om, rgb, depth, heights, hand, none, none, None, _model(RED), _model(BLUE), _model(BROWN), SegmentConfig()
    )
    expected = np.zeros((h, w), bool)
    expected[30:35, 30:35] = True
    np.testing.assert_array_equal(out, expected)
