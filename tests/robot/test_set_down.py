"""The end of a follow path: a straight set-down onto the goal and an early release above a tall peg."""

import numpy as np

from ditto_core.robot.plan import PlanConfig, _early_release, _PalmCheck, _set_down


def _poses(points: list[tuple[float, float, float]]) -> np.ndarray:
    T = np.repeat(np.eye(4)[None], len(points), axis=0)
    T[:, :3, 3] = points
    return T


def test_set_down_ends_in_a_vertical_descent_and_leaves_level_paths_alone() -> None:
    cfg = PlanConfig()
    # lifted 15 cm, then a diagonal down onto the goal 10 cm further (cuts the corner over a peg)
    path = _poses([(0, 0, 0), (0, 0, 0.05), (0.1, 0, 0.15), (0.15, 0, 0.08), (0.2, 0, 0.0)])
    out = _set_down(path, cfg)
    np.testing.assert_allclose(out[:3], path[:3])  # up to the last waypoint >= 10 cm above the goal
    tail = out[3:]
    np.testing.assert_allclose(tail[:, :2, 3], np.tile([0.2, 0.0], (len(tail), 1)), atol=1e-12)  # above the goal
    assert tail[0, 2, 3] == 0.15 and tail[-1, 2, 3] == 0.0
    assert np.all(np.diff(tail[:, 2, 3]) < 0) and np.max(-np.diff(tail[:, 2, 3])) <= 0.01 + 1e-9
    # a level pull (a drawer) and an already vertical ending are unchanged
    level = _poses([(0, 0, 0.1), (0, -0.05, 0.1), (0, -0.15, 0.1)])
    assert _set_down(level, cfg) is level
    vertical = _poses([(0, 0, 0), (0.2, 0, 0.2), (0.2, 0, 0.0)])
    np.testing.assert_allclose(_set_down(vertical, cfg), vertical)


def test_set_down_below_the_full_height_an_insertion_from_a_low_hover() -> None:
    """A charger carried 4.5 cm above its socket (never 10 cm over the goal): the demo's sampled frames cut
    the corner from the hover into the socket; the set-down starts at the last hover waypoint instead."""
    cfg = PlanConfig()
    path = _poses([(0, 0, 0.03), (0.02, 0, 0.075), (0.2, 0.01, 0.07), (0.21, 0.0, 0.025), (0.212, 0.0, 0.0)])
    out = _set_down(path, cfg)
    np.testing.assert_allclose(out[:3], path[:3])  # up to the last waypoint >= 0.8 x 7.5 cm above the end
    tail = out[3:]
    np.testing.assert_allclose(tail[:, :2, 3], np.tile([0.212, 0.0], (len(tail), 1)), atol=1e-12)
    assert tail[0, 2, 3] == 0.07 and tail[-1, 2, 3] == 0.0 and np.all(np.diff(tail[:, 2, 3]) < 0)
    # a path that ends at its highest point (a pour) or rises less than set_down_min is left alone
    pour = _poses([(0, 0, 0.0), (0.1, 0, 0.15), (0.15, 0, 0.16)])
    assert _set_down(pour, cfg) is pour
    low = _poses([(0, 0, 0.0), (0.0, 0, 0.015), (0.1, 0, 0.012), (0.12, 0, 0.0)])
    assert _set_down(low, cfg) is low


def test_early_release_above_a_peg_taller_than_the_fingers() -> None:
    """A ring held on its side (tcp 3.4 cm off the ring's axis, approach down) lowered onto a 14 cm peg:
    the palm (4.5 cm above the tcp) meets the peg's top before the ring is down; the hand lets go above."""
    peg = np.c_[np.zeros(60), np.zeros(60), np.linspace(0.0, 0.14, 60)]
    palm = _PalmCheck(peg, 0.003)
    down = np.diag([1.0, -1.0, -1.0])  # tool z (approach) pointing down, closing axis along y
    obj = _poses([(0.3, 0.0, 0.25), (0.0, 0.0, 0.25)] + [(0.0, 0.0, z) for z in np.arange(0.24, 0.0195, -0.01)])
    T_obj_ee = np.eye(4)
    T_obj_ee[:3, :3] = down
    T_obj_ee[:3, 3] = [0.0, 0.034, 0.0]
    cfg = PlanConfig()
    cut = _early_release(obj, T_obj_ee, palm, cfg)
    assert cut is not None
    z_tcp = (cut[-1] @ T_obj_ee)[2, 3]
    assert 0.14 - 0.045 < z_tcp < 0.14 - 0.045 + 0.02  # the lowest pose with the palm still above the peg
    assert 0 < cut[-1, 2, 3] - obj[-1, 2, 3] <= cfg.max_drop
    np.testing.assert_allclose(cut[-1, :2, 3], obj[-1, :2, 3], atol=1e-9)
    # also from sparse waypoints (one 20 cm segment down onto the goal): the cut lies inside the segment
    sparse = _poses([(0.3, 0.0, 0.25), (0.0, 0.0, 0.25), (0.0, 0.0, 0.02)])
    cut2 = _early_release(sparse, T_obj_ee, palm, cfg)
    assert cut2 is not None and abs(cut2[-1, 2, 3] - cut[-1, 2, 3]) < 0.015
    # a drop longer than allowed, or a release off to the side of the goal, is refused
    assert _early_release(obj, T_obj_ee, palm, PlanConfig(max_drop=0.03)) is None
    side = obj.copy()
    side[2:, 0, 3] = np.linspace(0.05, 0.0, len(side) - 2)  # still moving sideways while descending
    assert _early_release(side, T_obj_ee, palm, cfg) is None
