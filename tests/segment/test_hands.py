"""Hand masks: mediapipe on real frames (no hand), the fallback on a rendered demonstration."""

from __future__ import annotations

import numpy as np

from ditto_core.recording import MaskKind
from ditto_core.segment.hands import HandConfig, HandDetector, HandSource, hull_mask, object_margin, skin_mask

from .conftest import real_frame


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum()) / max(float((a | b).sum()), 1.0)


def test_real_frame_without_hand_is_reported_as_such() -> None:
    rgb, depth, _ = real_frame("mustard")
    with HandDetector() as det:
        res = det.detect(rgb, depth, rgb0=rgb, depth0=depth)
    assert res.source is HandSource.NONE
    assert not res.present and not res.mask.any()


def test_fallback_finds_the_rendered_hand(synth_demo) -> None:
    rec, gt = synth_demo
    t = gt["t_start"] + 3
    with HandDetector(HandConfig(use_mediapipe=False)) as det:
        obj = gt["masks"][MaskKind.OBJECT][t]
        res = det.detect(rec.rgb(t), rec.depth(t), rgb0=rec.rgb(0), depth0=rec.depth(0), object_mask=obj)
        none = det.detect(rec.rgb(0), rec.depth(0), rgb0=rec.rgb(0), depth0=rec.depth(0))
    assert res.source is HandSource.FALLBACK
    assert iou(res.mask, gt["masks"][MaskKind.HAND][t]) > 0.8
    assert none.source is HandSource.NONE


def test_hull_mask_covers_landmarks_and_skin_range() -> None:
    lm = np.array([[50 + 10 * np.cos(a), 40 + 10 * np.sin(a)] for a in np.linspace(0, 6, 21)])
    m = hull_mask(lm, (100, 120), dilate=0.1)
    assert m[40, 50] and not m[5, 5]
    assert m.sum() > np.pi * 10**2
    skin = np.full((2, 2, 3), (222, 173, 143), np.uint8)
    blue = np.full((2, 2, 3), (40, 90, 200), np.uint8)
    assert skin_mask(skin).all() and not skin_mask(blue).any()


def test_object_margin_is_the_dilated_object() -> None:
    """The margin kept out of the hand's changed regions: the tracked object dilated by ``object_margin`` px."""
    obj = np.zeros((60, 80), dtype=bool)
    obj[20:40, 20:40] = True
    m = object_margin(obj, HandConfig(object_margin=7))
    assert m[13:47, 30].all() and m[30, 13:47].all()  # 7 px on each side
    assert not m[12, 30] and not m[30, 47] and not m[0:5].any()
    assert (object_margin(obj, HandConfig(object_margin=0)) == obj).all()


def test_fallback_keeps_the_hand_of_the_previous_frame_inside_the_view() -> None:
    """An arm that entered from the border and now ends inside the view (a blue sleeve, 20 % skin): the changed
    region that lies in the previous frame's hand mask, is of its size and holds skin is still the hand; a small
    changed blob in it (a released cube), a region without skin and any region without a previous hand are not."""
    h, w = 120, 160
    rgb0 = np.full((h, w, 3), (200, 200, 200), np.uint8)
    depth0 = np.full((h, w), 1.0, np.float32)
    rgb, depth = rgb0.copy(), depth0.copy()
    rgb[30:70, 40:100] = (40, 60, 160)  # the sleeve and hand, 0.2 m closer, off the border
    rgb[30:38, 40:100] = (222, 173, 143)  # the hand: 20 % of the region skin-coloured (the rule's 30 % not met)
    depth[30:70, 40:100] = 0.8
    prev = np.zeros((h, w), bool)
    prev[25:70, 35:100] = True  # last frame's hand mask (there it still touched the border)
    cube = np.zeros((h, w), bool)
    cube[90:100, 120:130] = True
    rgb[cube], depth[cube] = (60, 60, 160), 0.9
    prev_cube = prev | cube
    with HandDetector(HandConfig(use_mediapipe=False, min_area=1e-3)) as det:
        res = det.detect(rgb, depth, rgb0=rgb0, depth0=depth0, previous=prev_cube)
        alone = det.detect(rgb, depth, rgb0=rgb0, depth0=depth0)
        off = HandDetector(HandConfig(use_mediapipe=False, min_area=1e-3, follow_fraction=0.0))
        res_off = off.detect(rgb, depth, rgb0=rgb0, depth0=depth0, previous=prev_cube)
        off.close()
    assert res.source is HandSource.FALLBACK
    assert res.mask[30:70, 40:100].all() and not res.mask[cube].any()
    assert alone.source is HandSource.NONE and res_off.source is HandSource.NONE
    # without a hand's worth of skin (a door swung closer than in frame 0 that the hand mask once covered): not hand
    rgb[30:38, 40:100] = (40, 60, 160)
    with HandDetector(HandConfig(use_mediapipe=False, min_area=1e-3)) as det:
        door = det.detect(rgb, depth, rgb0=rgb0, depth0=depth0, previous=prev_cube)
    assert door.source is HandSource.NONE
