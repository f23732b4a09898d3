"""The object mask's outline: object-coloured pixels of the hand's band, depth dropouts filled by colour, fingers
in front of the rendered surface."""

from __future__ import annotations

import numpy as np

from ditto_core.segment.boundary import fill_dropouts, fingers_in_front, grow_into_hand, hand_band
from ditto_core.segment.propagate import ColorModel, PropagateConfig

SKIN = (222, 173, 143)
BALL = (190, 210, 40)
TABLE = (120, 80, 50)
FACE = (70, 92, 119)  # a cup's end face: a blue-grey shade the frame-0 colours (BLUE) lack
BLUE = (50, 111, 176)
DOOR = (40, 70, 50)  # a dark green door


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


def _cube_scene() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A ball-coloured cube (rows 10-50, cols 10-70) on the table, rendered and seen at 0.70 m, the table at
    0.9 m: (rgb (60, 80, 3), silhouette, z-buffer (m), depth (m))."""
    rgb = np.zeros((60, 80, 3), np.uint8)
    rgb[:] = TABLE
    rgb[10:50, 10:70] = BALL
    sil = np.zeros((60, 80), bool)
    sil[10:50, 10:70] = True
    zbuf = np.where(sil, 0.70, np.inf).astype(np.float32)
    depth = np.full((60, 80), 0.9, np.float32)
    depth[10:50, 10:70] = 0.70
    return rgb, sil, zbuf, depth


def test_fingers_in_front_takes_whole_fingers_reaching_the_hand_not_the_object() -> None:
    """A cube (rows 10-50, cols 10-70) rendered at 0.70 m; a finger 2 cm in front of it from the hand mask (rows
    0-9) down to row 44; a ball-coloured patch in front (the lagging track) touching the hand; a skin-coloured
    bump in front that does not reach the hand; a dark, not skin-coloured surface in front reaching the hand."""
    rgb, sil, zbuf, depth = _cube_scene()
    rgb[0:45, 30:36] = SKIN
    depth[0:45, 30:36] = 0.68  # the finger
    depth[10:30, 50:60] = 0.68  # the ball itself in front of its (lagging) render, touching the hand mask
    rgb[35:45, 14:20] = SKIN
    depth[35:45, 14:20] = 0.68  # away from the hand
    rgb[10:40, 64:68] = DOOR
    depth[10:40, 64:68] = 0.66  # a dark surface in front (a lagging door), neither skin nor in the colour models
    hand = np.zeros((60, 80), bool)
    hand[0:10, 28:62] = True  # the fallback hand mask: the finger's root and the fist above the ball
    obj = sil & ~hand
    ball, skin = _model(BALL, 0), _model(SKIN, 1)
    got = fingers_in_front(sil, zbuf, depth, rgb, obj, hand, ball, skin)
    assert got[10:45, 30:36].all()  # the whole finger, not only its first 6 px next to the hand mask
    assert not got[10:30, 50:60].any()  # clearly object-coloured: the object
    assert not got[35:45, 14:20].any()  # in front, skin-coloured, but not reaching the hand
    assert got[10:12, 64:66].all()  # the dark surface: within 6 px of the hand and not clearly object-coloured ...
    assert not got[17:40, 64:68].any()  # ... but not skin: it does not extend the blob
    assert not (got & ~obj).any() and not got[:, 40:50].any()  # only object pixels in front of the surface
    # the reach: a gap of more than `reach` px between the hand mask and the finger leaves it
    far = hand.copy()
    far[3:10] = False
    assert not fingers_in_front(sil, zbuf, depth, rgb, obj, far, ball, skin, reach=6)[10:45, 30:36].any()
    assert fingers_in_front(sil, zbuf, depth, rgb, obj, far, ball, skin, reach=8)[10:45, 30:36].all()
    # within the depth margin (2 and 4 cm in front, margin 4.5 cm): on the surface, not a finger
    assert not fingers_in_front(sil, zbuf, depth, rgb, obj, hand, ball, skin, depth_margin=0.045).any()


def test_grow_into_hand_takes_the_depth_continuous_unseen_face_not_the_fingers() -> None:
    """A cup (cols 10-30) whose end face (cols 30-40, a colour neither model has) lies in the hand mask, and a
    finger (cols 40-50) on it: the face is depth-continuous with the cup mask, the finger is skin."""
    rgb = np.zeros((50, 60, 3), np.uint8)
    rgb[:] = TABLE
    rgb[10:40, 10:30] = BLUE
    rgb[10:40, 30:40] = FACE
    rgb[5:45, 40:50] = SKIN
    depth = np.full((50, 60), 0.9, np.float32)
    depth[10:40, 10:40] = 0.6 + 0.001 * np.arange(30, dtype=np.float32)[None, :]  # one smooth surface
    depth[5:45, 40:50] = 0.63  # the finger on the face's edge: depth-continuous with it
    obj = np.zeros((50, 60), bool)
    obj[10:40, 10:30] = True
    hand = np.zeros_like(obj)
    hand[3:47, 30:52] = True  # the dilated hull over the face and the finger
    blue, skin = _model(BLUE, 0), _model(SKIN, 1)
    cfg = PropagateConfig(grow_radius=12)
    got = grow_into_hand(obj, hand, rgb, depth, blue, skin, cfg)
    assert got[11:39, 30:40].all()  # the face, 10 px deep into the hand mask (its rows 10, 39: the table's edge)
    assert not got[:, 40:].any()  # the finger is clearly skin: stays hand
    assert not (got & ~hand).any()  # only hand-mask pixels are given
    # a depth edge (the face 5 cm behind the cup's rim) stops the growth
    stepped = depth.copy()
    stepped[10:40, 30:40] += 0.05
    assert not grow_into_hand(obj, hand, rgb, stepped, blue, skin, cfg)[10:40, 30:40].any()
    # excluded pixels (static scenery, fingers in front of the surface) are never given, nor what lies past them
    ex = np.zeros_like(obj)
    ex[:, 30:32] = True
    assert not grow_into_hand(obj, hand, rgb, depth, blue, skin, cfg, exclude=ex).any()
    # a thin strip of an ambiguous shade along the outline (a finger's shaded underside, 2 px) is not a face
    thin = hand.copy()
    thin[:, 32:] = False
    assert not grow_into_hand(obj, thin, rgb, depth, blue, skin, cfg).any()
    assert grow_into_hand(obj, thin, rgb, depth, blue, skin, cfg, min_area=0).sum() == 0  # the opening drops it
    # a face of the hand's own shade (clearly hand-coloured) is not taken; empty models: nothing
    face = _model(FACE, 2)
    assert not grow_into_hand(obj, hand, rgb, depth, blue, face, cfg)[10:40, 30:40].any()
    assert not grow_into_hand(obj, hand, rgb, depth, ColorModel(), skin, cfg).any()


def test_fingers_in_front_reaches_the_hand_through_the_vetoed_finger_centre() -> None:
    """A finger (cols 30-39, rows 10-45) lying on a cube 2 cm in front of it; the hand mask (rows 0-9) left it out
    down to its root. Its lit centre (cols 32-37) was vetoed as hand-coloured already (not in ``obj``, the root rows
    10-19 wholly); its shaded sides (cols 30-31, 38-39 from row 20) are strips more than ``reach`` px from the hand
    mask: they are fingers only through the centre (``via``), which itself is never returned."""
    rgb, sil, zbuf, depth = _cube_scene()
    rgb[10:45, 30:40] = SKIN
    depth[10:45, 30:40] = 0.68
    hand = np.zeros((60, 80), bool)
    hand[0:10, 25:45] = True
    vetoed = np.zeros_like(hand)
    vetoed[10:45, 32:38] = True
    vetoed[10:20, 30:40] = True
    obj = sil & ~hand & ~vetoed
    ball, skin = _model(BALL, 0), _model(SKIN, 1)
    sides = np.zeros_like(hand)
    sides[20:45, 30:32] = sides[20:45, 38:40] = True
    assert not fingers_in_front(sil, zbuf, depth, rgb, obj, hand, ball, skin)[sides].any()  # without: cube
    got = fingers_in_front(sil, zbuf, depth, rgb, obj, hand, ball, skin, via=vetoed)
    assert got[sides].all() and not (got & vetoed).any() and not (got & ~obj).any()
    assert not got[:, :30].any() and not got[:, 40:].any()  # the cube stays
    # a vetoed patch that does not reach the hand mask connects nothing
    apart = vetoed & (np.arange(60)[:, None] >= 20)
    assert not fingers_in_front(sil, zbuf, depth, rgb, obj, hand, ball, skin, via=apart)[sides].any()
