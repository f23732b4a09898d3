"""Held-out failure modes: a step without a majority consensus, a cube dropped after the release, blobs."""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.segment.articulated import static_while_moving
from ditto_core.segment.frame_masks import largest_blob
from ditto_core.segment.propagate import PropagateConfig, track_step
from ditto_core.segment.report import frame_ranges
from ditto_core.segment.timing import estimate_time_steps

from .synth import carry_profile

K = Intrinsics(200.0, 200.0, 79.5, 59.5, 160, 120)


def _three_motions(share: float) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
    """A plane at 0.7 m whose mask moves in three rigid blocks: the first holds ``share`` of the pixels,
    shifted 3 px right; the other two split the rest, shifted 3 px down and 3 px left (1 cm apart in 3D,
    beyond the 6 mm fit threshold). Returns the (forward, backward) flow, the depth and the mask."""
    h, w = K.height, K.width
    fw = np.zeros((h, w, 2), np.float32)
    mask = np.zeros((h, w), bool)
    w1 = int(round(120 * share))
    w2 = (120 - w1) // 2
    blocks = [(10, 10 + w1, (3.0, 0.0)), (10 + w1, 10 + w1 + w2, (0.0, 3.0)), (10 + w1 + w2, 130, (-3.0, 0.0))]
    for u0, u1, shift in blocks:
        mask[20:100, u0 + 4 : u1 - 4] = True  # a 4 px gap: forward-backward consistent inside each block
        fw[:, u0:u1] = shift
    depth = np.full((h, w), 0.7, np.float32)
    return (fw, -fw), depth, mask


def test_a_step_without_a_majority_consensus_is_no_step() -> None:
    # fingers closing over a ball drag its occluded pixels along: the correspondences hold several motions,
    # and the largest (40 %) is not the object's
    cfg = PropagateConfig()
    flow, depth, mask = _three_motions(0.4)
    step = track_step(flow, depth, depth, mask, K, cfg, np.random.default_rng(0))
    assert not step.ok
    # without the rule the 40 % block's motion would have been taken
    loose = track_step(flow, depth, depth, mask, K, PropagateConfig(min_inlier_fraction=0.0), np.random.default_rng(0))
    assert loose.ok and np.isclose(loose.T[0, 3], 3 * 0.7 / 200, atol=1e-3)
    # a majority (70 %) is a step: its motion, 3 px right at 0.7 m
    flow, depth, mask = _three_motions(0.7)
    step = track_step(flow, depth, depth, mask, K, cfg, np.random.default_rng(0))
    assert step.ok and np.isclose(step.T[0, 3], 3 * 0.7 / 200, atol=1e-3) and abs(step.T[1, 3]) < 1e-3


def test_release_of_a_cube_dropped_after_one_frame_of_hand_flow() -> None:
    release = 28
    d, x, rel = carry_profile(release=release)
    # the hand opens (one frame of relative flow), then the cube falls into the box: the hand's flow next to
    # a falling object is whatever the fall makes of it (here small), but the resting object moved by itself
    x[release + 2 : release + 4] += np.cumsum([0.02, 0.02])
    x[release + 4 :] = x[release + 3]
    rel[release + 1] = 3.0
    speed = np.abs(np.diff(x, prepend=0.0))
    assert estimate_time_steps(d, x, hand_motion=rel, speed=speed).time_steps.t_stop == release
    # one frame of relative flow while the object stays where it is: a flow glitch, not the release
    x2 = x.copy()
    x2[release + 2 :] = x2[release + 1]
    speed2 = np.abs(np.diff(x2, prepend=0.0))
    assert estimate_time_steps(d, x2, hand_motion=rel, speed=speed2).time_steps.t_stop != release


def test_largest_blob() -> None:
    m = np.zeros((30, 30), bool)
    m[2:5, 2:5] = True  # 9 px
    m[10:20, 10:14] = True  # 40 px
    m[25, 25] = True
    assert largest_blob(m).sum() == 40 and largest_blob(m)[15, 12]
    assert not largest_blob(np.zeros((4, 4), bool)).any()


def test_static_while_moving_marks_the_carcass_inside_not_the_part() -> None:
    h, w = K.height, K.width
    depth_prev = np.full((h, w), 1.0, np.float32)  # a wall at 1 m
    depth = depth_prev.copy()
    depth[:, 100:] = 0.95  # the part, pulled 5 cm towards the camera
    M = np.eye(4)
    M[2, 3] = -0.05
    cand = np.ones((h, w), bool)
    flags = static_while_moving(cand, depth, depth_prev, M, K, 0.01)
    assert flags[:, :95].all()  # the wall kept its depth, and the part's motion does not explain it
    assert not flags[:, 100:].any()  # the part's pixels changed depth: not static
    # while the part rests every surface agrees with both: no evidence
    assert not static_while_moving(cand, depth_prev, depth_prev, np.eye(4), K, 0.01).any()


def test_frame_ranges_joins_consecutive_frames() -> None:
    assert frame_ranges([9, 3, 4, 5, 7]) == "3-5, 7, 9"
    assert frame_ranges([2]) == "2"
    assert frame_ranges([]) == ""
