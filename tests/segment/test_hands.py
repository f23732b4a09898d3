"""Hand masks: mediapipe on real frames (no hand), the fallback on a rendered demonstration."""

from __future__ import annotations

import numpy as np

from ditto_core.recording import MaskKind
from ditto_core.segment.hands import HandConfig, HandDetector, HandSource, hull_mask, skin_mask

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
