"""Task checks read the physical state: inside / outside the container, drawer and door openings, upright."""

import mujoco
import numpy as np

from ditto_core.scenes import joint_name, sample_scene
from ditto_core.sim.scene import build_sim_scene
from ditto_core.sim.success import TaskMonitor


def _set_free_pose(model, data, name: str, pos) -> None:
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}/free")
    a = model.jnt_qposadr[jid]
    data.qpos[a : a + 3] = pos
    data.qpos[a + 3 : a + 7] = [1, 0, 0, 0]
    mujoco.mj_forward(model, data)


def test_place_in_container() -> None:
    spec = sample_scene("sponge_tray", 0)
    model, data = build_sim_scene(spec).compile()
    mon = TaskMonitor(spec)
    assert not mon.outcome(model, data).ok  # at its start pose, beside the tray
    tray = spec.secondary
    assert tray is not None
    p = np.array(tray.pos) + [0, 0, 0.03]
    _set_free_pose(model, data, spec.manipulated.name, p)
    o = mon.outcome(model, data)
    assert o.ok, o.reason
    _set_free_pose(model, data, spec.manipulated.name, p + [0.3, 0, 0])
    assert not mon.outcome(model, data).ok


def test_drawer_and_cabinet_thresholds() -> None:
    for task, good, bad in (("drawer_open", 0.12, 0.05), ("cabinet_open", np.deg2rad(35), np.deg2rad(20))):
        spec = sample_scene(task, 0)
        model, data = build_sim_scene(spec).compile()
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint_name(spec.manipulated))
        mon = TaskMonitor(spec)
        data.qpos[model.jnt_qposadr[jid]] = good
        mujoco.mj_forward(model, data)
        assert mon.outcome(model, data).ok
        data.qpos[model.jnt_qposadr[jid]] = bad
        mujoco.mj_forward(model, data)
        assert not mon.outcome(model, data).ok


def test_paperroll_upright() -> None:
    spec = sample_scene("paperroll", 0)
    model, data = build_sim_scene(spec).compile()
    mon = TaskMonitor(spec)
    assert not mon.outcome(model, data).ok  # lying
    _set_free_pose(model, data, spec.manipulated.name, [0.0, 0.0, 0.12])  # identity rotation: axis up
    assert mon.outcome(model, data).ok
