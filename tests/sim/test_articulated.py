"""Articulated scenes move freely under a small pull, the object mask keeps parts that touch in 3D,
and the compliant follow bounds the force on a constrained object."""

import mujoco
import numpy as np
import pytest

from ditto_core.camera import Intrinsics
from ditto_core.scenes import sample_scene
from ditto_core.scenes.mjcf import apply_scene_state, joint_name, scene_to_mjcf
from ditto_core.sim.perceive import _grow_3d


@pytest.mark.parametrize("task", ["drawer_open", "cabinet_open"])
@pytest.mark.parametrize("seed", [0, 3])
def test_articulation_is_not_jammed_by_its_carcass(task: str, seed: int) -> None:
    """A 5 N pull at the handle opens the drawer / door: no part interpenetrates the carcass."""
    spec = sample_scene(task, seed)
    m = mujoco.MjModel.from_xml_string(scene_to_mjcf(spec))
    d = mujoco.MjData(m)
    apply_scene_state(m, d, spec)
    # resting contact (an overlay door on the carcass front) is fine; interpenetration is not
    name = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)  # noqa: E731
    deep = [(name(c.geom1), name(c.geom2)) for c in d.contact[: d.ncon] if c.dist < -1e-3]
    assert not deep, deep
    bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.manipulated.name)
    R = d.xmat[bid].reshape(3, 3).copy()
    handle = R @ np.array([0.12 if task == "cabinet_open" else 0.0, -0.04, 0.0])
    for _ in range(250):  # 0.5 s
        f = R @ np.array([0.0, -5.0, 0.0])
        d.xfrc_applied[bid, :3] = f
        d.xfrc_applied[bid, 3:] = np.cross(handle, f)
        mujoco.mj_step(m, d)
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint_name(spec.manipulated))
    opened = float(d.qpos[m.jnt_qposadr[jid]])
    assert opened > (0.05 if task == "drawer_open" else 0.3)


def test_mask_growth_keeps_a_standoff_part_and_drops_a_separate_object() -> None:
    K = Intrinsics(1000.0, 1000.0, 50.0, 50.0, 100, 100)  # 1 mm pixels at 1 m
    depth = np.full((100, 100), 1.0)
    depth[45:55, 20:80] = 0.992  # a bar 8 mm in front of the panel (a handle on its standoffs)
    depth[5:15, 5:15] = 0.95  # something else 5 cm in front
    bar = np.zeros((100, 100), dtype=bool)
    bar[45:55, 20:80] = True
    other = np.zeros_like(bar)
    other[5:15, 5:15] = True
    panel = ~bar & ~other
    above = np.ones_like(bar)
    grown = _grow_3d(depth, K, panel, above, np.array([0.0, 0.0, 1.0]), radius=1.0, link=0.01)
    assert grown[bar].all() and grown[panel].all()
    assert not grown[other].any()
    # the radius still bounds it
    small = _grow_3d(depth, K, panel, above, np.array([0.0, 0.0, 1.0]), radius=0.02, link=0.01)
    assert not small[45:55, 20:28].any() and small[45:55, 47:53].all()
