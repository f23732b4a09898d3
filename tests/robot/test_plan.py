"""Trajectory composition and time parameterisation within the joint limits."""

import numpy as np

from ditto_core.robot.panda import Q_HOME, PandaKinematics
from ditto_core.robot.plan import ee_path_from_object_path, interpolate_poses, offset_along_approach
from ditto_core.robot.timing import time_parameterize
from ditto_core.scenes._se3 import axis_angle_quat, pose


def test_ee_path_moves_rigidly_with_the_object() -> None:
    rng = np.random.default_rng(0)
    T_bc = pose(rng.normal(size=3), axis_angle_quat(rng.normal(size=3), 0.7))
    T_co = np.stack([pose(rng.normal(size=3), axis_angle_quat(rng.normal(size=3), a)) for a in (0.1, 0.5, 1.0)])
    T_oe = pose([0, 0, 0.1], axis_angle_quat([1, 0, 0], np.pi))
    ee = ee_path_from_object_path(T_bc, T_co, T_oe)
    for t in range(3):
        assert np.allclose(ee[t], T_bc @ T_co[t] @ T_oe)
        # the hand in the object frame stays the same
        assert np.allclose(np.linalg.inv(T_bc @ T_co[t]) @ ee[t], T_oe)


def test_interpolation_bounds_steps_and_keeps_the_ends() -> None:
    a = pose([0, 0, 0])
    b = pose([0.1, 0.05, 0], axis_angle_quat([0, 0, 1], 1.0))
    d = interpolate_poses(np.stack([a, b]), max_step=0.01, max_angle=0.05)
    assert np.allclose(d[0], a) and np.allclose(d[-1], b)
    steps = np.linalg.norm(np.diff(d[:, :3, 3], axis=0), axis=1)
    assert steps.max() <= 0.01 + 1e-9 and len(d) >= 21


def test_offset_along_approach() -> None:
    T = pose([0, 0, 0.2], axis_angle_quat([1, 0, 0], np.pi))  # approach pointing down
    assert np.allclose(offset_along_approach(T, 0.1)[:3, 3], [0, 0, 0.3])


def test_time_parameterisation_respects_velocity_and_acceleration_limits() -> None:
    kin = PandaKinematics()
    rng = np.random.default_rng(1)
    q = Q_HOME + np.cumsum(rng.normal(0, 0.1, (30, 7)), axis=0)
    for speed in (1.0, 0.3):
        tp = time_parameterize(q, v_max=kin.velocity_limit, a_max=kin.acceleration_limit, speed=speed)
        ts = np.linspace(0, tp.duration, 2000)
        assert np.all(np.abs(tp.velocity(ts)) <= speed * kin.velocity_limit * 1.01)
        assert np.all(np.abs(tp.acceleration(ts)) <= speed * kin.acceleration_limit * 1.05)
        assert np.allclose(tp.sample(tp.times), q)  # passes through every waypoint
        assert np.allclose(tp.velocity(0.0), 0) and np.allclose(tp.velocity(tp.duration), 0)
