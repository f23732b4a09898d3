"""Physical scenes: every task compiles with the robot, the arm sits where the IK model assumes, no GT leaks."""

import mujoco
import numpy as np
import pytest

from ditto_core.robot.panda import ARM_JOINTS, PandaKinematics
from ditto_core.scenes import TASKS, sample_scene
from ditto_core.sim.live import Q_OBSERVE, live_from_spec
from ditto_core.sim.scene import build_sim_scene


@pytest.mark.parametrize("task", TASKS)
def test_every_task_compiles_with_the_robot(task: str) -> None:
    sim = build_sim_scene(sample_scene(task, 1))
    model, data = sim.compile()
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, sample_scene(task, 1).manipulated.name) >= 0
    assert model.nu == 8
    mujoco.mj_step(model, data)  # no instability at the start
    assert np.all(np.isfinite(data.qpos))


def test_arm_base_pose_matches_the_kinematic_model() -> None:
    sim = build_sim_scene(sample_scene("coke_tray", 0))
    model, data = sim.compile()
    kin = PandaKinematics()
    rng = np.random.default_rng(0)
    adr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ARM_JOINTS]
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    for _ in range(20):
        q = rng.uniform(kin.lower, kin.upper)
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        T = sim.T_world_base @ kin.fk(q)
        assert np.abs(T[:3, 3] - data.site_xpos[site]).max() < 1e-6


def test_live_observation_is_rgbd_without_masks() -> None:
    live = live_from_spec(sample_scene("sponge_tray", 3), resolution=(160, 120))
    rec = live.recording
    assert rec.num_frames == 1 and rec.rgb(0).shape == (120, 160, 3)
    d = rec.depth(0)
    assert np.isfinite(d).mean() > 0.9 and 0.3 < np.nanmedian(d) < 2.0
    for kind in ("object", "secondary", "hand"):
        assert rec.mask(kind, 0) is None  # nothing of the simulator's segmentation reaches the loop
    assert np.allclose(live.sim.q_start, Q_OBSERVE)
    # the camera extrinsics are consistent: T_base_cam = T_base_world @ T_world_cam
    assert np.allclose(live.T_base_cam, np.linalg.inv(live.sim.T_world_base) @ live.T_world_cam)


def test_robot_mounted_camera_sees_the_table() -> None:
    live = live_from_spec(sample_scene("coke_tray", 2), resolution=(160, 120), camera="robot")
    assert live.sim.camera.name == "live"
    d = live.recording.depth(0)
    assert np.isfinite(d).mean() > 0.9
    # the camera rides on the base: its pose in the base frame does not depend on where the base parks
    assert np.allclose(live.T_base_cam, np.linalg.inv(live.sim.T_world_base) @ live.T_world_cam)
