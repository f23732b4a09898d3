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


def _bar_penetration(m: mujoco.MjModel, d: mujoco.MjData, charger: int, bar: int) -> float:
    """The deepest penetration (m, >= 0) between the charger's and the socket bar's geoms."""
    deepest = 0.0
    for c in d.contact[: d.ncon]:
        bodies = {int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])}
        if bodies == {charger, bar}:
            deepest = max(deepest, -float(c.dist))
    return deepest


def test_the_planned_set_down_slides_the_prongs_into_the_pocket_where_the_cut_corner_hits_the_bar() -> None:
    """The demonstration's sampled frames cut the corner from the 4.5 cm hover into the socket; the plan's
    set-down (:func:`ditto_core.robot.plan._set_down`) replaces it by a level move and a straight descent.
    Swept kinematically (the charger set to every 1 mm pose of the path), the straight descent never
    touches the bar before it is seated; the corner cut drives a prong into the bar (over 1 mm deep)."""
    from ditto_core.robot.plan import PlanConfig, _set_down, interpolate_poses

    spec = sample_scene("plug_charger", 0)
    m = mujoco.MjModel.from_xml_string(scene_to_mjcf(spec))
    d = mujoco.MjData(m)
    apply_scene_state(m, d, spec)
    T_bar = spec.secondary.T_world_body  # type: ignore[union-attr]
    T_goal = T_bar @ np.asarray(spec.goal.T_secondary_object, dtype=np.float64)
    side = T_bar[:3, 1]  # across the bar: the pocket's tight direction for the prongs (6.5 mm per side)
    keys = np.repeat(T_goal[None], 4, axis=0)
    keys[0, :3, 3] += side * 0.15 + [0, 0, 0.045]  # carried at the hover height
    keys[1, :3, 3] += side * 0.03 + [0, 0, 0.045]  # the last hover frame, 3 cm short of the socket
    keys[2, :3, 3] += side * 0.008 + [0, 0, 0.012]  # a sampled frame on the diagonal
    cfg = PlanConfig()
    charger = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.manipulated.name)
    bar = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.secondary.name)  # type: ignore[union-attr]
    jadr = m.jnt_qposadr[m.body_jntadr[charger]]

    def sweep(path: np.ndarray) -> float:
        worst = 0.0
        for T in interpolate_poses(path, max_step=0.001, max_angle=0.01):
            if T[2, 3] < T_goal[2, 3] + 0.002:
                break  # seated (the body rests on the bar's top): contact is expected
            q = np.zeros(4)
            mujoco.mju_mat2Quat(q, T[:3, :3].ravel())
            d.qpos[jadr : jadr + 3] = T[:3, 3]
            d.qpos[jadr + 3 : jadr + 7] = q
            mujoco.mj_forward(m, d)
            worst = max(worst, _bar_penetration(m, d, charger, bar))
        return worst

    planned = _set_down(keys, cfg)
    assert np.allclose(planned[-6:, :2, 3], T_goal[:2, 3])  # the end is a straight descent
    assert sweep(planned) < 1e-4
    assert sweep(keys) > 0.001
