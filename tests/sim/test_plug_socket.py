"""The socket bar's goal socket is a pocket: a charger let go just above it seats (prongs in, body on the bar)."""

import mujoco
import numpy as np
import pytest

from ditto_core.scenes import sample_scene
from ditto_core.scenes.mjcf import apply_scene_state, scene_to_mjcf


@pytest.mark.parametrize("seed", [0, 1])
def test_charger_dropped_over_the_goal_socket_seats_within_tolerance(seed: int) -> None:
    spec = sample_scene("plug_charger", seed)
    m = mujoco.MjModel.from_xml_string(scene_to_mjcf(spec))
    d = mujoco.MjData(m)
    apply_scene_state(m, d, spec)
    goal = np.asarray(spec.goal.T_secondary_object, dtype=np.float64)
    T_goal = spec.secondary.T_world_body @ goal  # type: ignore[union-attr]
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.manipulated.name)
    jadr = m.jnt_qposadr[m.body_jntadr[bid]]
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, T_goal[:3, :3].ravel())
    d.qpos[jadr : jadr + 3] = T_goal[:3, 3] + [0.0, 0.0, 0.01]  # 1 cm above the seated pose
    d.qpos[jadr + 3 : jadr + 7] = q
    for _ in range(int(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    err = float(np.linalg.norm(d.xpos[bid] - T_goal[:3, 3]))
    assert err < spec.goal.tol_pos, err
    # and it did not seat on a solid top: the body is at the pocket's height, not 1.4 cm higher (prongs on top)
    assert abs(d.xpos[bid][2] - T_goal[2, 3]) < 0.005
