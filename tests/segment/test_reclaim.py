"""Object pixels the hand mask swallowed: colour reclaim of blobs next to the object, blob adjacency."""

from __future__ import annotations

import numpy as np

from ditto_core.segment.propagate import ColorModel, color_reclaim
from ditto_core.segment.track import dilate_mask, touching

SKIN = (222, 173, 143)
BALL = (190, 210, 40)  # a yellow-green tennis ball
TABLE = (120, 80, 50)


def _models() -> tuple[ColorModel, ColorModel]:
    rng = np.random.default_rng(0)
    obj, hand = ColorModel(), ColorModel()
    ball = np.clip(np.array(BALL) + rng.normal(0, 6, (40, 40, 3)), 0, 255).astype(np.uint8)
    skin = np.clip(np.array(SKIN) + rng.normal(0, 6, (60, 60, 3)), 0, 255).astype(np.uint8)
    obj.add(ball, np.ones((40, 40), bool))
    hand.add(skin, np.ones((60, 60), bool))
    return obj, hand


def test_object_coloured_blob_inside_the_hand_mask_is_reclaimed() -> None:
    obj, hand = _models()
    rgb = np.zeros((80, 100, 3), np.uint8)
    rgb[:] = TABLE
    rgb[10:70, 20:90] = SKIN  # the fist ...
    rgb[30:45, 30:48] = BALL  # ... with the ball showing between the fingers
    rgb[60, 80] = BALL  # one stray ball-coloured pixel (noise): no blob
    hand_mask = np.zeros((80, 100), bool)
    hand_mask[8:72, 18:92] = True  # the dilated hand mask also covers some table
    got = color_reclaim(rgb, hand_mask, obj, hand)
    ball = np.zeros_like(hand_mask)
    ball[30:45, 30:48] = True
    assert (got & ball).sum() >= 0.9 * ball.sum()
    assert not (got & ~ball).any()  # neither skin, nor the table, nor the stray pixel
    # only candidates are reclaimed
    assert not color_reclaim(rgb, hand_mask & ~ball, obj, hand).any()
    # a hand-coloured object: its pixels are not clearly its own, nothing is taken from the hand
    assert not color_reclaim(rgb, hand_mask, hand, hand).any()
    # empty colour models: no evidence, nothing reclaimed
    assert not color_reclaim(rgb, hand_mask, ColorModel(), hand).any()


def test_touching_keeps_only_blobs_next_to_the_mask() -> None:
    regions = np.zeros((30, 30), bool)
    regions[5:10, 5:10] = True  # next to the mask
    regions[20:25, 20:25] = True  # far away
    mask = np.zeros_like(regions)
    mask[10:15, 5:10] = True  # shares the edge row 9/10 with the first blob
    got = touching(regions, mask)
    assert got[5:10, 5:10].all() and not got[20:25, 20:25].any()
    assert not touching(regions, np.zeros_like(mask)).any()
    d = dilate_mask(mask, 2)
    assert d[8, 7] and not d[7, 7] and (d & mask).sum() == mask.sum()


def test_dilate_mask_equals_the_full_image_dilation() -> None:
    import cv2

    rng = np.random.default_rng(0)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (15, 15))
    for _ in range(10):
        m = rng.random((60, 80)) > 0.995
        m[0, 3] = True  # at the border
        assert (dilate_mask(m, 7) == cv2.dilate(m.astype(np.uint8), k).astype(bool)).all()


def test_pixels_in_front_of_the_rendered_surface_are_not_the_object() -> None:
    from ditto_core.segment.track import in_front

    sil = np.zeros((20, 20), bool)
    sil[5:15, 5:15] = True
    zb = np.where(sil, 0.8, np.inf).astype(np.float32)
    depth = np.full((20, 20), 0.8, np.float32)
    depth[5:15, 8:10] = 0.78  # a finger 2 cm in front of the object
    depth[5:15, 12] = 0.797  # 3 mm: sensor noise on the object
    depth[5:15, 3] = 0.5  # outside the silhouette: not judged here
    depth[14, 5] = np.nan  # no depth: not judged
    got = in_front(sil, zb, depth, np.ones_like(sil), 0.006)
    assert got[5:15, 8:10].all() and got.sum() == 20
    assert not in_front(sil, zb, depth, np.zeros_like(sil), 0.006).any()


def test_grow_to_table_reaches_the_table_at_the_segment_depth() -> None:
    from ditto_core.segment.config import SegmentConfig
    from ditto_core.segment.track import grow_to_table

    cfg = SegmentConfig()
    # a face turned to the camera at 0.5 m (fy 600 px: 0.83 mm per image row) standing on the table at row 60
    fy, z = 600.0, 0.5
    rows = np.arange(80, dtype=np.float64)[:, None]
    heights = np.repeat((60 - rows) * z / fy, 40, axis=1).astype(np.float32)
    depth = np.full((80, 40), z, np.float32)
    seg = heights > cfg.table.min_height  # the tabletop segment stops 12 mm above the table
    strip = (heights > cfg.bottom_height) & ~seg  # ~11 rows down to 3 mm above it
    assert strip.any(axis=1).sum() > 9
    near = grow_to_table(seg, heights, depth, cfg)  # 8 px without the camera's focal length
    assert not (near & strip).all() and (near & ~seg).any()
    full = grow_to_table(seg, heights, depth, cfg, fy)
    assert (full & strip).sum() == strip.sum()  # the whole strip ...
    assert not (full & ~seg & ~strip).any()  # ... and nothing of the table below it
