"""Grasp/release timing and the appendix secondary-object heuristic, on constructed inputs."""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.segment.secondary import choose_secondary, min_distance
from ditto_core.segment.timing import TimingConfig, estimate_time_steps


def _demo_signals(n=40, grasp=10, release=28):
    d = np.full(n, np.nan)
    d[3:grasp] = np.linspace(0.2, 0.01, grasp - 3)
    d[grasp : release + 1] = 0.002
    d[release + 1 :] = np.linspace(0.01, 0.2, n - release - 1)
    x = np.zeros(n)
    s = np.clip((np.arange(n) - grasp - 1) / (release - grasp - 1), 0, 1)
    x[:] = 0.3 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    rel = np.full(n, np.nan)
    rel[4 : grasp + 1] = 8.0
    rel[grasp + 1 : release + 1] = 0.2
    rel[release + 1 :] = 12.0
    return d, x, rel


def test_timing_from_flow_cue_and_fallback() -> None:
    d, x, rel = _demo_signals()
    est = estimate_time_steps(d, x, hand_motion=rel)
    assert (est.time_steps.t_start, est.time_steps.t_stop) == (11, 28)
    plain = estimate_time_steps(d, x)  # distance + motion only
    assert abs(plain.time_steps.t_start - 10) <= 2 and abs(plain.time_steps.t_stop - 28) <= 3
    assert est.source == {"t_start": "auto", "t_stop": "auto"}


def test_user_overrides_win_and_no_motion_gives_none() -> None:
    d, x, rel = _demo_signals()
    est = estimate_time_steps(d, x, TimingConfig(t_start_override=5, t_stop_override=30), hand_motion=rel)
    assert (est.time_steps.t_start, est.time_steps.t_stop) == (5, 30)
    assert est.source == {"t_start": "user", "t_stop": "user"}
    still = estimate_time_steps(d, np.zeros_like(x))
    assert still.time_steps.t_start is None and still.time_steps.t_stop is None


def test_min_distance_and_secondary_choice() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(100, 3))
    assert min_distance(a, a + np.array([20.0, 0, 0])) > 10
    assert min_distance(a, a[:3]) == 0.0
    assert min_distance(a, np.zeros((0, 3))) == float("inf")
    # two flat segments at 0.5 m depth; the object stands right next to the second one
    K = Intrinsics(100.0, 100.0, 49.5, 49.5, 100, 100)
    depth = np.full((100, 100), 0.5, np.float32)
    m1 = np.zeros((100, 100), bool)
    m1[10:20, 10:20] = True
    m2 = np.zeros((100, 100), bool)
    m2[60:80, 60:80] = True
    obj = np.array([[(80 - 49.5) / 100 * 0.5, (70 - 49.5) / 100 * 0.5, 0.5]])
    ch = choose_secondary([m1, m2], depth, K, obj)
    assert ch.index == 1 and ch.distances[1] < 0.008 < 0.1 < ch.distances[0]
    far = choose_secondary([m1, m2], depth, K, obj + np.array([0, 0, 1.0]), max_distance=0.05)
    assert far.index is None


def test_secondary_distance_on_static_pixels_only() -> None:
    """A far wall segment that took a few pixels at the object's depth (a depth edge) is not 'touching' it."""
    K = Intrinsics(100.0, 100.0, 49.5, 49.5, 100, 100)
    depth0 = np.full((100, 100), 1.2, np.float32)  # frame 0: the wall 1.2 m away
    depth = depth0.copy()
    wall = np.zeros((100, 100), bool)
    wall[0:20, :] = True
    depth[18:20, 40:42] = 0.6  # 4 mixed-depth pixels of the wall segment at the held object's depth
    obj = np.array([[(41 - 49.5) / 100 * 0.6, (21 - 49.5) / 100 * 0.6, 0.6]])  # the object just below them
    static = np.abs(depth - depth0) < 0.01
    assert choose_secondary([wall], depth, K, obj).index == 0  # the plain minimal distance: ~1 cm
    ch = choose_secondary([wall], depth, K, obj, static=static)
    assert ch.index is None and ch.distances[0] > 0.5


def test_t_start_of_a_part_starting_slowly_under_a_holding_hand() -> None:
    """The hand closes on a drawer handle at frame 10 and holds still; the drawer starts slowly (0.9, 2, 4, then
    10 mm per frame) and the tracker lags behind it, so the hand's relative flow rises for two frames before the
    motion onset: that is not the hand arriving, the grasp stays at frame 10."""
    n = 40
    v = np.zeros(n)
    v[16:19] = [0.0009, 0.002, 0.004]
    v[19:30] = 0.01
    x = np.cumsum(v)
    d = np.full(n, 0.02)
    d[:10] = np.linspace(0.3, 0.03, 10)
    rel = np.full(n, 0.1)
    rel[:4] = np.nan
    rel[4:10] = 8.0  # the approach
    rel[16:18] = 1.6  # the tracker lagging behind the slowly starting drawer
    est = estimate_time_steps(d, x, hand_motion=rel, speed=v)
    assert est.motion_onset is not None and est.motion_onset > 17
    assert est.time_steps.t_start == 10
    # the same relative flow with the drawer still at rest (the hand re-grasping) moves the grasp after it
    v2 = v.copy()
    v2[16:18] = 0.0
    est2 = estimate_time_steps(d, np.cumsum(v2), hand_motion=rel, speed=v2)
    assert est2.time_steps.t_start == 18
