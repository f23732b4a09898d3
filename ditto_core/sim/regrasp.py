"""Re-grasps: when the hand closes on a grasp that does not hold the object as planned, try the next ranked one.

:func:`ditto_core.sim.execute.execute_plan` stops at the close when the fingers missed the object or closed to far
less than the planned width (an edge or corner pinch: the object turned between the pads), re-opens the hand and
backs out to the pre-grasp. :func:`execute_with_regrasps` then plans the next ranked grasps from where the arm is
(via the home posture, above the scene) and executes again, up to ``max_regrasps`` times. Only what the robot
senses enters: the finger width and contacts; the object cloud and the warped trajectory are the run's (an object
the failed close moved is not re-observed).

Also here: :func:`max_tilt_deg` and :func:`max_lift`, what the warped trajectory does to the object, which select
the grasp rules that apply (edge contacts, the mass-centre term of the ranking).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ditto_core.errors import NoReachableGrasp
from ditto_core.robot.plan import MotionPlan
from ditto_core.sim.execute import ExecutionResult

__all__ = ["Attempts", "execute_with_regrasps", "max_tilt_deg", "max_lift"]


def max_tilt_deg(T_base_object: np.ndarray) -> float:
    """Largest angle (deg) between the object's first and any later up direction, (T, 4, 4) poses in a +z-up frame:
    how far the trajectory tilts it (a pour ~75-165 deg; carrying or turning it about the vertical ~0)."""
    R = np.asarray(T_base_object)[:, :3, :3]
    up0 = R[0].T @ np.array([0.0, 0.0, 1.0])  # the world's up in the object's first frame
    c = np.einsum("tij,j->ti", R, up0)[:, 2]  # that direction carried by the object, its z in the world
    return float(np.degrees(np.arccos(np.clip(c.min(), -1.0, 1.0))))


def max_lift(T_base_object: np.ndarray) -> float:
    """Metres the (T, 4, 4) poses (+z up) raise the object's origin above its first pose at most (0 for a drawer
    pulled level): where it is lifted, the grasp carries its weight."""
    z = np.asarray(T_base_object)[:, 2, 3]
    return float(max(z.max() - z[0], 0.0))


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
