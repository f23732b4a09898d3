"""The paperroll scene: a roll the Panda hand can hold (thinner than its 8 cm stroke), lying still on the
table; the single-view antipodal sampler finds grasps across it (none on the old 11 cm roll); the upright
check on set states."""

from dataclasses import replace

import mujoco
import numpy as np

from ditto_core.camera import lift_depth
from ditto_core.errors import NoReachableGrasp
from ditto_core.robot.grasp import FreeSpace, GraspConfig, sample_antipodal_grasps
from ditto_core.scenes import sample_scene
from ditto_core.scenes.spec import SceneSpec
from ditto_core.scenes.tasks import ROLL_HALF_LENGTH, ROLL_RADIUS
from ditto_core.sim.live import live_from_spec
from ditto_core.sim.scene import build_sim_scene
from ditto_core.sim.success import TaskMonitor

CFG = GraspConfig(elevations_deg=(-90.0, -65.0, -40.0), azimuths=8, rolls=6)


def _roll_view(spec: SceneSpec) -> tuple[np.ndarray, np.ndarray, FreeSpace, np.ndarray]:
    """The rendered live view of ``spec`` (320 x 240, arm folded away) in the world frame: the roll's points
    (cut out with the true roll pose: a test, not the pipeline), all points, free space, the camera centre."""
    live = live_from_spec(spec, resolution=(320, 240))
    depth, K = live.recording.depth(0), live.recording.intrinsics
    pts_cam, _ = lift_depth(depth, K, np.isfinite(depth) & (depth < 2.0))
    T_wc = live.T_world_cam
    pts = pts_cam @ T_wc[:3, :3].T + T_wc[:3, 3]
    roll = spec.manipulated
    local = (pts - np.array(roll.pos)) @ roll.T_world_body[:3, :3]
    r, hh = roll.parts[0].size
    on = (np.hypot(local[:, 0], local[:, 1]) < r + 0.004) & (np.abs(local[:, 2]) < hh + 0.004) & (pts[:, 2] > 0.003)
    return pts[on], pts, FreeSpace(depth, K, T_wc), T_wc[:3, 3]


def test_the_roll_is_thinner_than_the_stroke_and_lies_still() -> None:
    spec = sample_scene("paperroll", 2)
    roll = spec.manipulated
    assert roll.parts[0].size[0] == ROLL_RADIUS and 0.08 - 2 * CFG.clearance > 2 * ROLL_RADIUS
    model, data = build_sim_scene(spec).compile()
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, roll.name)
    p0 = np.array(spec.manipulated.pos)
    for _ in range(int(1.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    assert np.linalg.norm(data.xpos[bid] - p0) < 0.003  # rests on its side, does not roll away
    assert not TaskMonitor(spec).outcome(model, data).ok  # lying: not upright


def test_the_sampler_grasps_the_lying_roll_across_it_and_not_the_old_wide_roll() -> None:
    spec = sample_scene("paperroll", 1)
    obj, scene, free, eye = _roll_view(spec)
    grasps = sample_antipodal_grasps(obj, scene, viewpoint=eye, config=CFG, free_space=free)
    axis = spec.manipulated.T_world_body[:3, 2]
    across = [
        g
        for g in grasps
        if g.width < 2 * ROLL_RADIUS + 0.006  # pads on opposite sides of the mantle (a chord or the diameter)
        and abs(g.T_frame_tcp[:3, 1] @ axis) < 0.2  # closing across the axis, not along it
        and g.T_frame_tcp[2, 2] < -0.5  # from above
    ]
    assert len(across) >= 10, [(round(g.width, 3), round(float(g.T_frame_tcp[:3, 1] @ axis), 2)) for g in grasps[:20]]
    # the scene's former roll (solid, 11 cm across) in the same pose: no grasp across it
    wide = replace(
        spec.manipulated,
        parts=(replace(spec.manipulated.parts[0], size=(0.055, ROLL_HALF_LENGTH)),),
        pos=(spec.manipulated.pos[0], spec.manipulated.pos[1], 0.055),
    )
    spec_w = replace(spec, objects=tuple(wide if o.role == "manipulated" else o for o in spec.objects))
    obj, scene, free, eye = _roll_view(spec_w)
    try:
        grasps_w = sample_antipodal_grasps(obj, scene, viewpoint=eye, config=CFG, free_space=free)
    except NoReachableGrasp:
        grasps_w = []
    assert not [g for g in grasps_w if abs(g.T_frame_tcp[:3, 1] @ axis) < 0.2 and g.width > 0.04]


def test_upright_check_on_set_states() -> None:
    spec = sample_scene("paperroll", 0)
    model, data = build_sim_scene(spec).compile()
    mon = TaskMonitor(spec)
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{spec.manipulated.name}/free")
    a = model.jnt_qposadr[jid]

    def tilted(deg: float) -> bool:
        q = np.zeros(4)
        mujoco.mju_axisAngle2Quat(q, np.array([1.0, 0.0, 0.0]), np.deg2rad(deg))
        data.qpos[a : a + 3] = [0.0, 0.0, ROLL_HALF_LENGTH]
        data.qpos[a + 3 : a + 7] = q
        mujoco.mj_forward(model, data)
        return mon.outcome(model, data).ok

    assert tilted(0.0) and tilted(10.0) and tilted(180.0)  # standing on either end
    assert not tilted(25.0) and not tilted(90.0)  # the goal tolerance is 0.3 rad (17 deg)
