"""The MuJoCo model generated from the URDF and Pinocchio's model have the same kinematics."""

import mujoco
import numpy as np

from ditto_core.robot.panda import ARM_JOINTS, FINGER_OPEN, PandaKinematics, panda_mjcf


def _robot_model() -> mujoco.MjModel:
    assets, body, acts, eq = panda_mjcf()
    xml = (
        f"<mujoco><compiler angle='radian'/><asset>{assets}</asset><worldbody>{body}</worldbody>"
        f"<actuator>{acts}</actuator><equality>{eq}</equality></mujoco>"
    )
    return mujoco.MjModel.from_xml_string(xml)


def test_fk_pinocchio_matches_mujoco_on_random_configurations() -> None:
    m = _robot_model()
    d = mujoco.MjData(m)
    kin = PandaKinematics()
    adr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ARM_JOINTS]
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.uniform(kin.lower, kin.upper)
        d.qpos[adr] = q
        mujoco.mj_kinematics(m, d)
        T = kin.fk(q)
        assert np.abs(T[:3, 3] - d.site_xpos[site]).max() < 1e-6
        assert np.abs(T[:3, :3] - d.site_xmat[site].reshape(3, 3)).max() < 1e-6
        # every link origin too, not only the tool
        for i in range(1, 8):
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"panda_link{i}")
            assert np.abs(kin.fk(q, f"panda_link{i}")[:3, 3] - d.xpos[bid]).max() < 1e-6


def test_joint_limits_and_actuators_follow_the_urdf() -> None:
    m = _robot_model()
    kin = PandaKinematics()
    for i, j in enumerate(ARM_JOINTS):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        assert np.allclose(m.jnt_range[jid], [kin.lower[i], kin.upper[i]])
    assert m.nu == 8  # seven arm joints + one gripper actuator
    gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper")
    # negative targets are allowed: the execution squeezes with the saturated 70 N (a force-controlled grasp)
    assert np.allclose(m.actuator_ctrlrange[gid], [-FINGER_OPEN, FINGER_OPEN])
    assert np.allclose(m.actuator_forcerange[gid], [-70.0, 70.0])


def test_fingers_are_coupled() -> None:
    m = _robot_model()
    d = mujoco.MjData(m)
    d.ctrl[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper")] = 0.03
    for k in range(7):
        d.ctrl[k] = [0, -0.785, 0, -2.356, 0, 1.571, 0.785][k]
    for _ in range(1500):
        mujoco.mj_step(m, d)
    f1 = d.qpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "panda_finger_joint1")]
    f2 = d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "panda_finger_joint2")]]
    assert abs(f1 - 0.03) < 2e-3 and abs(f1 - f2) < 1e-3
