"""Grasp/path selection helpers: lift-off from the support, palm clearance along the path, posture seeds."""

import numpy as np
import pytest

from ditto_core.errors import NoReachableGrasp
from ditto_core.robot.panda import Q_HOME, PandaKinematics
from ditto_core.robot.plan import PlanConfig, _lift_off, _PalmCheck, _posture_seeds, interpolate_poses, plan_motion
from ditto_core.scenes._se3 import axis_angle_quat, pose


def _down(p) -> np.ndarray:
    return pose(p, axis_angle_quat([1, 0, 0], np.pi))  # tool approach pointing down


def test_lift_off_rises_along_the_table_normal_before_moving_sideways() -> None:
    cfg = PlanConfig()
    a, b = _down([0.5, 0.0, 0.1]), _down([0.7, 0.0, 0.3])  # diagonal pick-up: sideways while still low
    dense = interpolate_poses(np.stack([a, b]), max_step=0.01, max_angle=0.05)
    lifted = _lift_off(dense, cfg)
    assert np.allclose(lifted[0], a) and np.allclose(lifted[-1], b)
    z = lifted[:, 2, 3]
    low = z < z[0] + cfg.lift_height - 1e-9
    # while the hand is below the lift height it moves only vertically
    assert np.allclose(lifted[low, 0, 3], a[0, 3]) and np.allclose(lifted[low, 1, 3], a[1, 3])
    assert np.all(np.diff(np.linalg.norm(lifted[:, :3, 3] - lifted[0, :3, 3], axis=1)[: int(low.sum()) + 1]) >= 0)
    # the original path moved sideways immediately
    assert dense[1, 0, 3] > a[0, 3] + 1e-3


def test_lift_off_leaves_level_and_vertical_paths_alone() -> None:
    cfg = PlanConfig()
    level = interpolate_poses(np.stack([_down([0.5, 0, 0.2]), _down([0.3, 0, 0.2])]), max_step=0.01, max_angle=0.05)
    assert np.array_equal(_lift_off(level, cfg), level)  # a drawer pull stays level
    up = interpolate_poses(np.stack([_down([0.5, 0, 0.1]), _down([0.5, 0, 0.3])]), max_step=0.01, max_angle=0.05)
    assert np.array_equal(_lift_off(up, cfg), up)


def test_palm_check_sees_obstacles_near_the_palm_only() -> None:
    # a wall of points 10 cm behind the tcp along -z of the tool (the palm spans z in [-15.5, -4.5] cm)
    g = np.stack(np.meshgrid(np.linspace(-0.3, 0.3, 61), np.linspace(-0.3, 0.3, 61)), -1).reshape(-1, 2)
    wall = np.column_stack([g[:, 0], g[:, 1], np.full(len(g), 0.30)])  # horizontal plane at z = 0.30
    check = _PalmCheck(wall, 0.005)
    start = _down([0.0, 0.0, 0.05])
    # approach down: the palm is above the tcp; a tcp at z = 0.19 puts the palm top (z + 0.155) 4.5 cm clear
    clear = np.stack([start, _down([0.0, 0.0, 0.10]), _down([0.0, 0.0, 0.12])])
    assert not check(clear)
    hit = np.stack([start, _down([0.0, 0.0, 0.10]), _down([0.0, 0.0, 0.20])])  # palm top at 0.355 > 0.30
    assert check(hit)
    # poses within 2 cm of the grasp are the sampler's business (it checked them with its own margin)
    assert not check(np.stack([_down([0.0, 0.0, 0.20]), _down([0.0, 0.0, 0.21])]))


def test_posture_seeds_stay_within_the_limits_and_differ() -> None:
    kin = PandaKinematics()
    seeds = _posture_seeds(Q_HOME, kin.lower, kin.upper, 4)
    assert len(seeds) == 4 and np.array_equal(seeds[0], Q_HOME)
    for s in seeds:
        assert np.all(s >= kin.lower) and np.all(s <= kin.upper)
    assert min(np.abs(s - Q_HOME).max() for s in seeds[1:]) > 0.5


def test_plan_reports_the_joint_margin_and_rejects_a_palm_collision() -> None:
    kin = PandaKinematics()
    T_grasp = kin.fk(Q_HOME + np.array([0.2, 0.2, 0.0, 0.1, 0.0, 0.1, 0.0]))
    T_obj0 = pose([T_grasp[0, 3], T_grasp[1, 3], T_grasp[2, 3] - 0.03])
    lift = [T_obj0 @ pose([0, 0, dz]) for dz in (0.0, 0.05, 0.10)]
    T_bo = np.stack(lift)
    plan = plan_motion(kin, [T_grasp], T_base_object=T_bo, q_start=Q_HOME)
    lo, hi = kin.lower, kin.upper
    # the margin covers the planned part from the pre-grasp on (not the unfolding from the observation pose)
    qs = np.vstack([plan.follow.q, plan.retreat.q])
    assert plan.joint_margin <= float(np.min(np.minimum(qs - lo, hi - qs))) + 1e-9
    assert plan.joint_margin > 0
    # a ceiling just above the lifted palm: no variant of the grasp can follow the lift
    top = T_grasp[2, 3] + 0.10 + 0.1  # tcp rises 10 cm; the palm reaches about 15.5 cm behind the tcp
    g = np.stack(np.meshgrid(np.linspace(-0.4, 0.4, 81), np.linspace(-0.4, 0.4, 81)), -1).reshape(-1, 2)
    ceiling = np.column_stack([g[:, 0] + T_grasp[0, 3], g[:, 1] + T_grasp[1, 3], np.full(len(g), top)])
    approach_down = T_grasp[2, 2] < -0.5
    if approach_down:
        with pytest.raises(NoReachableGrasp, match="palm collides"):
            plan_motion(kin, [T_grasp], T_base_object=T_bo, q_start=Q_HOME, obstacles=ceiling)
