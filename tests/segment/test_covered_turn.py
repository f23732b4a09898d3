"""A step fitted on the few correspondences left while the object is being covered is refused when it turns it."""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.rigid import rotation_angle
from ditto_core.segment.propagate import PropagateConfig, track_step

K = Intrinsics(200.0, 200.0, 79.5, 59.5, 160, 120)


def _turn(degrees: float, kept_rows: int) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """A 40 x 40 px patch of a plane at 0.7 m around the principal point whose flow turns it ``degrees`` about
    the optical axis (a rigid turn about the camera's z axis, depth unchanged); frame b has depth only where the
    first ``kept_rows`` rows of the patch land (the rest is covered: no correspondence there).
    Returns the (forward, backward) flow, depth a, depth b and the mask."""
    h, w = K.height, K.width
    a = np.radians(degrees)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    vs, us = np.mgrid[0:h, 0:w].astype(np.float64)
    p = np.stack([us - K.cx, vs - K.cy], axis=-1)
    fw = (p @ R.T - p).astype(np.float32)
    bw = (p @ R - p).astype(np.float32)  # the inverse turn: forward-backward consistent everywhere
    mask = np.zeros((h, w), bool)
    mask[40:80, 60:100] = True
    depth_a = np.full((h, w), 0.7, np.float32)
    depth_b = np.full((h, w), np.nan, np.float32)
    dst = np.round(np.stack([us, vs], axis=-1) + fw).astype(int)
    for v, u in zip(*np.nonzero(mask[40 : 40 + kept_rows] if kept_rows else np.zeros((0, 0), bool)), strict=True):
        ub, vb = dst[40 + v, u]
        depth_b[vb, ub] = 0.7
    return (fw, bw), depth_a, depth_b, mask


def test_a_turn_fitted_on_the_few_pixels_left_uncovered_is_no_step() -> None:
    # seed-23 tennisball demo_1, frame 10: fingers close over the ball from above; 40 of its 631 sampled pixels
    # keep a correspondence, and their fit turns the ball by 69 degrees (and moves it 6 cm into the hand)
    cfg = PropagateConfig()
    rng = np.random.default_rng(0)
    flow, da, db, mask = _turn(40.0, kept_rows=3)  # 120 of 1600 px (7.5 %) keep their correspondence
    assert not track_step(flow, da, db, mask, K, cfg, rng).ok
    # without the rule the cover's turn would have been taken
    loose = track_step(flow, da, db, mask, K, PropagateConfig(covered_fraction=0.0), rng)
    assert loose.ok and abs(_degrees(loose.T) - 40.0) < 1.0


def test_a_turn_with_its_pixels_in_view_and_a_small_turn_when_covered_are_followed() -> None:
    cfg = PropagateConfig()
    rng = np.random.default_rng(0)
    flow, da, _db, mask = _turn(40.0, kept_rows=0)
    step = track_step(flow, da, da, mask, K, cfg, rng)  # every pixel keeps its correspondence
    assert step.ok and abs(_degrees(step.T) - 40.0) < 1.0
    flow, da, db, mask = _turn(10.0, kept_rows=3)  # few correspondences, but a plausible turn
    step = track_step(flow, da, db, mask, K, cfg, rng)
    assert step.ok and abs(_degrees(step.T) - 10.0) < 1.0


def _degrees(T: np.ndarray) -> float:
    return float(np.degrees(rotation_angle(T)))
