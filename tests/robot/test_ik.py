"""IK reaches reachable poses within the limits, raises IKFailed otherwise, and follows paths continuously."""

import numpy as np
import pytest

from ditto_core.errors import IKFailed
from ditto_core.robot.ik import IKConfig, pose_error, solve_ik, solve_path
from ditto_core.robot.panda import Q_HOME, PandaKinematics
from ditto_core.robot.plan import interpolate_poses


@pytest.fixture(scope="module")
def kin() -> PandaKinematics:
    return PandaKinematics()


def test_reaches_random_reachable_poses(kin: PandaKinematics) -> None:
    rng = np.random.default_rng(3)
    for _ in range(30):
        q_true = rng.uniform(kin.lower + 0.05, kin.upper - 0.05)
        T = kin.fk(q_true)
        r = solve_ik(kin, T, rng=rng)
        e = pose_error(kin.fk(r.q), T)
        assert np.linalg.norm(e[:3]) < 1e-3 and np.linalg.norm(e[3:]) < 0.01
        assert kin.within_limits(r.q)


def test_unreachable_pose_raises_ikfailed(kin: PandaKinematics) -> None:
    T = np.eye(4)
    T[:3, 3] = [1.5, 0.0, 0.4]  # beyond the 0.855 m reach
    with pytest.raises(IKFailed, match="no joint configuration"):
        solve_ik(kin, T, config=IKConfig(restarts=3))
    with pytest.raises(IKFailed, match="finite 4x4"):
        solve_ik(kin, np.full((4, 4), np.nan))


def test_path_is_continuous_and_accurate(kin: PandaKinematics) -> None:
    T0 = kin.fk(Q_HOME)
    T1 = T0.copy()
    T1[:3, 3] += [0.1, -0.15, -0.2]
    dense = interpolate_poses(np.stack([T0, T1]), max_step=0.01)
    q = solve_path(kin, dense, q_start=Q_HOME)
    assert np.abs(np.diff(np.vstack([Q_HOME, q]), axis=0)).max() < IKConfig().max_joint_step
    for Ti, qi in zip(dense, q, strict=True):
        assert np.linalg.norm(kin.fk(qi)[:3, 3] - Ti[:3, 3]) < 1e-3


def test_path_through_unreachable_waypoint_names_it(kin: PandaKinematics) -> None:
    T0 = kin.fk(Q_HOME)
    far = T0.copy()
    far[:3, 3] = [1.4, 0.0, 0.3]
    with pytest.raises(IKFailed, match="waypoint 1"):
        solve_path(kin, np.stack([T0, far]), q_start=Q_HOME, config=IKConfig(restarts=1))
