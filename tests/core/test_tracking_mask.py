"""sampling.tracking_mask: the object's visible pixels (not under the hand), or the object with the hand."""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.recording import MaskKind, Recording
from ditto_core.sampling import sample_frames_with_masks, tracking_mask

K = Intrinsics(fx=100.0, fy=100.0, cx=20.0, cy=15.0, width=40, height=30)


def _recording(obj: list[np.ndarray], hand: list[np.ndarray | None]) -> Recording:
    n = len(obj)
    masks: dict[MaskKind, dict[int, np.ndarray]] = {MaskKind.OBJECT: dict(enumerate(obj)), MaskKind.HAND: {}}
    masks[MaskKind.HAND] = {i: h for i, h in enumerate(hand) if h is not None}
    return Recording.from_arrays(np.zeros((n, 30, 40, 3), np.uint8), np.ones((n, 30, 40), np.float32), K, masks=masks)


def _box(v0: int, v1: int, u0: int, u1: int) -> np.ndarray:
    m = np.zeros((30, 40), bool)
    m[v0:v1, u0:u1] = True
    return m


def test_object_pixels_under_the_hand_mask_are_the_hand() -> None:
    hand = _box(0, 30, 0, 20)
    # frame 0: 10x10 object, half of it drawn over the hand (the hand is in front there): 50 visible pixels
    # frame 1: the segmenter's mask of an object hidden in the fist (its last visible mask over the hand)
    # frame 2: no overlap (rendered ground truth): the mask itself
    obj = [_box(10, 20, 15, 25), _box(10, 20, 5, 15), _box(10, 20, 25, 35)]
    rec = _recording(obj, [hand, hand, hand])
    m0, with_hand0 = tracking_mask(rec, 0, 40)
    assert not with_hand0 and m0 is not None
    assert m0.sum() == 50 and not (m0 & hand).any() and (m0 | hand)[obj[0]].all()
    m1, with_hand1 = tracking_mask(rec, 1, 40)  # no visible pixel: tracked with the hand holding it
    assert with_hand1 and m1 is not None and np.array_equal(m1, hand)
    m2, with_hand2 = tracking_mask(rec, 2, 40)
    assert not with_hand2 and m2 is not None and np.array_equal(m2, obj[2])
    # 50 visible pixels are too few for 60: object and hand
    m0b, with_hand0b = tracking_mask(rec, 0, 60)
    assert with_hand0b and m0b is not None and np.array_equal(m0b, hand | obj[0])


def test_an_object_wholly_under_the_hand_without_hand_tracking_is_skipped() -> None:
    hand = _box(0, 30, 0, 20)
    obj = [_box(10, 20, 25, 35), _box(10, 20, 5, 15), _box(10, 20, 25, 35)]
    rec = _recording(obj, [None, hand, None])
    assert tracking_mask(rec, 1, 0) == (None, False)  # min_pixels 0: never the hand; nothing visible
    assert tracking_mask(rec, 0, 40)[0] is not None  # no hand mask: the object mask as it is
    frames, notes = sample_frames_with_masks(rec, 3, (), 0)
    assert 1 not in frames and any("frame 1 has no object mask" in s for s in notes)
