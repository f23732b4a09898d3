"""Re-grasps: a close that missed or pinched an edge backs out, and the next ranked grasp is planned and executed."""

from dataclasses import replace

import numpy as np
import pytest

from ditto_core.errors import NoReachableGrasp
from ditto_core.robot.plan import MotionPlan
from ditto_core.robot.timing import time_parameterize
from ditto_core.sim.execute import ExecConfig, ExecutionResult, _Backward, closed_as_planned
from ditto_core.sim.object_motion import max_lift
from ditto_core.sim.regrasp import execute_with_regrasps


def _plan(rank: int = 0) -> MotionPlan:
    q = np.zeros((2, 7))
    q[1, 0] = 0.3
    p = time_parameterize(q, v_max=np.ones(7), a_max=np.ones(7))
    return MotionPlan(np.eye(4), 0.06, np.eye(4), np.zeros((1, 4, 4)), p, p, p, rank, 1, {}, approach_in_s=p.duration)


def test_a_hand_closed_to_half_the_planned_width_pinched_an_edge() -> None:
    cfg = ExecConfig()
    assert closed_as_planned(0.031, 0.064, cfg)  # across the 60 mm side as planned (62 of 64 mm)
    assert closed_as_planned(0.0205, 0.066, cfg)  # a squeezed sponge: 41 of 66 mm
    assert not closed_as_planned(0.0127, 0.066, cfg)  # the plug's corner pinch: 25 of 66 mm
    assert not closed_as_planned(0.0168, 0.066, cfg)  # 34 of 66 mm
    assert closed_as_planned(0.0, float("nan"), cfg)  # no planned width: nothing to compare (the gap check decides)


def test_backing_out_runs_the_straight_move_in_backwards() -> None:
    p = _plan().approach
    back = _Backward(p, p.duration, p.duration - 0.5 * p.duration)
    assert back.duration == pytest.approx(0.5 * p.duration)
    assert np.allclose(back.sample(0.0), p.sample(p.duration))
    assert np.allclose(back.sample(back.duration), p.sample(0.5 * p.duration))
    t = 0.3 * back.duration
    assert np.allclose(back.velocity(t), -p.velocity(p.duration - t))


def _results(*backed: bool) -> list[ExecutionResult]:
    return [
        ExecutionResult(grasp_ok=not b, grasp_reason="pinch" if b else "", backed_out=b, wall_time_physics=1.0)
        for b in backed
    ]


def test_a_backed_out_grasp_is_replaced_by_the_next_ranked_one() -> None:
    results = _results(True, False)
    firsts: list[int] = []

    def replan(first: int) -> MotionPlan:
        firsts.append(first)
        return _plan(rank=2)  # the third of the remaining grasps was the first reachable one

    att = execute_with_regrasps(lambda p: results.pop(0), _plan(rank=1), replan, max_regrasps=2)
    assert firsts == [2]  # the grasps after the failed rank 1
    assert att.plan.grasp_index == 4  # rank 2 of the list from rank 2 on
    assert att.result.grasp_ok and len(att.regrasps) == 1 and "rank 1: pinch" in att.regrasps[0]
    assert att.physics_cpu_s == pytest.approx(2.0)  # both attempts' physics counted


def test_regrasps_stop_at_the_limit_and_when_nothing_else_is_reachable() -> None:
    results = _results(True, True, True, True)
    att = execute_with_regrasps(lambda p: results.pop(0), _plan(), lambda f: _plan(), max_regrasps=2)
    assert len(att.regrasps) == 2 and not att.result.grasp_ok and len(results) == 1

    def none(first: int) -> MotionPlan:
        raise NoReachableGrasp("none")

    att = execute_with_regrasps(lambda p: _results(True)[0], _plan(), none, max_regrasps=2)
    assert att.regrasps == [] and att.result.backed_out
    # a grasp that did not back out (blocked, or held) is never retried
    att = execute_with_regrasps(lambda p: replace(_results(True)[0], backed_out=False), _plan(), none, max_regrasps=2)
    assert att.regrasps == []


def test_max_lift_tells_a_carried_object_from_a_level_pull() -> None:
    T = np.tile(np.eye(4), (5, 1, 1))
    T[:, 0, 3] = np.linspace(0.0, 0.2, 5)  # a drawer pulled level
    assert max_lift(T) == pytest.approx(0.0)
    T[:, 2, 3] = [0.0, 0.05, 0.08, 0.04, -0.01]  # picked up, carried, set down lower
    assert max_lift(T) == pytest.approx(0.08)
