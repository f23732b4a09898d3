"""In MuJoCo: a close far narrower than the planned width backs the hand out to the pre-grasp instead of lifting."""

import numpy as np
import pytest

from ditto_core.robot.plan import offset_along_approach, plan_motion
from ditto_core.sim.execute import execute_plan
from ditto_core.sim.live import Q_UNFOLD, render_live_scene
from ditto_core.sim.run import kinematics


def _can_plan(width: float):  # type: ignore[no-untyped-def]
    """A top-down grasp 2 cm below the top of the coke can (its true pose: a test, not the loop), lifting it 5 cm."""
    live = render_live_scene("coke_tray", 1, resolution=(160, 120))
    can = live.spec.manipulated
    T_wo = np.eye(4)
    T_wo[:3, 3] = can.pos
    T_bo0 = np.linalg.inv(live.sim.T_world_base) @ T_wo
    T_bo = np.stack([T_bo0, T_bo0.copy()])
    T_bo[1, 2, 3] += 0.05
    Tg = np.eye(4)
    Tg[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach straight down, closing along -y
    Tg[:3, 3] = T_bo0[:3, 3] + [0.0, 0.0, 0.065 - 0.02]
    kin = kinematics()
    plan = plan_motion(
        kin, [Tg], grasp_widths=[width], T_base_object=T_bo, q_start=live.sim.q_start, q_via=Q_UNFOLD[None]
    )
    model, data = live.sim.compile()
    body = {model.body(can.name).id}  # type: ignore[attr-defined]
    return kin, plan, model, data, body


@pytest.mark.slow
def test_a_pinch_backs_out_and_a_grasp_as_planned_lifts() -> None:
    # the plan believed the can 13 cm wide: the fingers stop at its 6.6 cm (51 %): not the grasp that was planned
    kin, plan, model, data, body = _can_plan(0.13)
    res = execute_plan(model, data, plan, object_bodies=body)
    assert not res.grasp_ok and res.backed_out and "pinch" in res.grasp_reason
    assert res.motion_reason == "not attempted"
    q = np.array([data.qpos[model.joint(f"panda_joint{i + 1}").qposadr[0]] for i in range(7)])  # type: ignore[attr-defined]
    pre = offset_along_approach(plan.grasp_T_base_ee, 0.1)
    assert np.linalg.norm(kin.fk(q)[:3, 3] - pre[:3, 3]) < 0.01  # back at the pre-grasp, open
    # the same grasp planned with the can's width closes as planned and carries it
    kin, plan, model, data, body = _can_plan(0.066)
    res = execute_plan(model, data, plan, object_bodies=body)
    assert res.grasp_ok and not res.backed_out and res.motion_ok
