"""Re-grasps: when the hand closes on a grasp that does not hold the object as planned, try the next ranked one.

:func:`ditto_core.sim.execute.execute_plan` stops at the close when the fingers missed the object or closed to far
less than the planned width (an edge or corner pinch: the object turned between the pads), re-opens the hand and
backs out to the pre-grasp. :func:`execute_with_regrasps` then plans the next ranked grasps from where the arm is
(via the home posture, above the scene) and executes again, up to ``max_regrasps`` times. Only what the robot
senses enters: the finger width and contacts; the object cloud and the warped trajectory are the run's (an object
the failed close moved is not re-observed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

from ditto_core.errors import NoReachableGrasp
from ditto_core.robot.plan import MotionPlan
from ditto_core.sim.execute import ExecutionResult

__all__ = ["Attempts", "execute_with_regrasps"]


@dataclass
class Attempts:
    """The final execution and plan, and one line per re-grasp (why the grasp before it was given up)."""

    result: ExecutionResult
    plan: MotionPlan
    regrasps: list[str] = field(default_factory=list)
    physics_cpu_s: float = 0.0  # over all attempts
    render_s: float = 0.0
    max_tracking_error: float = 0.0


def execute_with_regrasps(
    execute: Callable[[MotionPlan], ExecutionResult],
    plan: MotionPlan,
    replan: Callable[[int], MotionPlan],
    *,
    max_regrasps: int,
) -> Attempts:
    """Execute ``plan``; while the grasp failed at the close and the hand backed out, re-plan and execute again.

    ``execute(plan)`` runs a plan in the (continuing) simulation; ``replan(first_rank)`` plans the ranked grasps
    from ``first_rank`` on from the arm's current configuration, its ``grasp_index`` counted from ``first_rank``
    (raises :class:`NoReachableGrasp` when none is reachable). The returned plan's ``grasp_index`` is the rank
    in the whole list.
    """
    res = execute(plan)
    out = Attempts(res, plan, physics_cpu_s=res.wall_time_physics, render_s=res.wall_time_render)
    out.max_tracking_error = res.max_tracking_error
    while res.backed_out and len(out.regrasps) < max_regrasps:
        first = out.plan.grasp_index + 1
        try:
            nxt = replan(first)
        except NoReachableGrasp:
            break
        out.regrasps.append(f"grasp rank {out.plan.grasp_index}: {res.grasp_reason}")
        out.plan = replace(nxt, grasp_index=nxt.grasp_index + first, tried=out.plan.tried + nxt.tried)
        res = execute(out.plan)
        out.result = res
        out.physics_cpu_s += res.wall_time_physics
        out.render_s += res.wall_time_render
        out.max_tracking_error = max(out.max_tracking_error, res.max_tracking_error)
    return out
