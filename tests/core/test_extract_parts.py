"""The named parts of extract_trajectory: the per-step quality gate (accept_step), the chaining of motions
(chain_motions), what a step's estimate carries (extract_steps.Tracked) and how a re-tracked step chooses between
its direct estimate and the chain through an intermediate frame (StepTracker.tracked)."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from ditto_core.documents import StepMetrics
from ditto_core.errors import TrackingFailed
from ditto_core.extract_steps import StepTracker, Tracked, is_good
from ditto_core.rigid import rotation_angle
from ditto_core.trajectory import ExtractConfig, accept_step, chain_motions


def _motion(angle: float, t: tuple[float, float, float]) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    M = np.eye(4)
    M[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    M[:3, 3] = t
    return M


def _metrics(inliers: int, weak: bool, via: list[int] | None = None) -> StepMetrics:
    return StepMetrics(
        correspondences=400, inliers=inliers, inlier_ratio=inliers / 400, rmse=0.001, weak=weak, via=via or []
    )


def test_chained_poses_follow_the_relative_motions() -> None:
    T0 = np.eye(4)
    T0[:3, 3] = (0.1, -0.05, 0.7)
    motions = [_motion(0.1, (0.01, 0.0, 0.0)), _motion(-0.25, (0.0, 0.02, -0.01)), _motion(0.05, (0.0, 0.0, 0.03))]
    poses = chain_motions(T0, motions)
    assert len(poses) == 4 and poses[0] is T0
    for t, M in enumerate(motions):  # T_cam_object[t+1] = motions[t] @ T_cam_object[t]
        np.testing.assert_allclose(poses[t + 1], M @ poses[t], atol=1e-15)
    # turns about one axis add up: 0.1 - 0.25 + 0.05 = -0.1 rad, translations are turned with the later motions
    assert rotation_angle(poses[3][:3, :3]) == pytest.approx(0.1, abs=1e-12)
    np.testing.assert_allclose(poses[3][:3, :3], _motion(-0.1, (0, 0, 0))[:3, :3], atol=1e-12)


def test_the_gate_passes_a_good_step_and_warns_about_weak_and_re_tracked_ones() -> None:
    cfg = ExtractConfig()
    M = _motion(0.02, (0.0, 0.0, 0.01))
    warns: list[str] = []
    out, st = accept_step(Tracked((M, _metrics(300, False))), 2, 10, 13, cfg, "ep", warns)
    assert out is M and st.inliers == 300 and warns == []
    accept_step(Tracked((M, _metrics(40, True, via=[11, 12]))), 3, 13, 16, cfg, "ep", warns)
    assert len(warns) == 2
    assert warns[0] == "step 3 (frames 13 -> 16) was tracked through frames [11, 12]"
    assert warns[1].startswith("step 3 (frames 13 -> 16) is weak: 40 inliers of 400 (ratio 0.10; minimum 100")
    assert "mark frame 16 bad" in warns[1]


def test_the_gate_raises_on_a_failed_step_or_flags_an_identity() -> None:
    failed = Tracked("0 correspondences", frozenset({5}))
    with pytest.raises(TrackingFailed, match=r"ep: step 1 \(frames 4 -> 7\): 0 correspondences; .*mark frame 7 bad"):
        accept_step(failed, 1, 4, 7, ExtractConfig(), "ep", [])
    warns: list[str] = []
    M, st = accept_step(failed, 1, 4, 7, ExtractConfig(on_failure="identity"), "ep", warns)
    assert np.array_equal(M, np.eye(4)) and st.weak and st.inliers == 0 and st.correspondences == 0
    assert warns == ["step 1 (frames 4 -> 7): 0 correspondences; motion set to identity and flagged weak "
                     "(on_failure='identity')"]  # fmt: skip


def test_an_estimate_carries_its_hand_tracked_frames() -> None:
    direct = Tracked((np.eye(4), _metrics(30, True)), frozenset({3}), sparse=True, disputed=True)
    merged = direct.with_proxied({4, 3})
    assert merged.proxied == {3, 4} and direct.proxied == {3}  # frozen: the direct estimate is unchanged
    assert not merged.sparse and not merged.disputed  # the flags describe a direct estimate only
    assert merged.estimate is direct.estimate
    assert not is_good(direct.estimate) and not is_good("failed")
    assert is_good((np.eye(4), _metrics(300, False)))


class _Steps(StepTracker):
    """A StepTracker whose direct estimates are given (by (fa, fb)) and whose intermediate frame is the middle."""

    def __init__(self, estimates: dict[tuple[int, int], Tracked]) -> None:
        self.cfg, self.bad, self._nested, self.timings = ExtractConfig(), set(), 0, defaultdict(float)
        self.estimates = estimates

    def direct(self, fa: int, fb: int, seed: int, with_hand: bool = False) -> Tracked:
        return self.estimates[(fa, fb)]

    def middle(self, fa: int, fb: int) -> tuple[int | None, bool]:
        return ((fa + fb) // 2 if fb - fa > 1 else None), False


def _ratio_metrics(inliers: int, correspondences: int, weak: bool, free_space: float = 0.0) -> StepMetrics:
    return StepMetrics(
        correspondences=correspondences, inliers=inliers, inlier_ratio=inliers / correspondences, rmse=0.001,
        weak=weak, free_space=free_space,
    )  # fmt: skip


@pytest.mark.parametrize("disputed", [True, False])
def test_a_disputed_direct_estimate_gives_way_to_a_weak_chain_that_fits_better(disputed: bool) -> None:
    """The direct estimate 37 -> 40 (100 of 101 inliers, not weak) is re-tracked through frame 38 (sparse, or
    disputed: its refinement was rejected); the first half is weak (2.5 % of its points moved into free space,
    105 of 105 inliers), the second good. A disputed estimate is no better evidence than a weak one: the chain with
    the higher inlier ratio replaces it (still weak, so the hand may be tried next); a merely sparse estimate that
    nothing contradicts stays."""
    M_direct, M1, M2 = (
        _motion(0.03, (-0.006, 0.03, 0.003)),
        _motion(0.0, (0.0066, -0.003, 0.0024)),
        _motion(0.001, (0.0044, -0.0012, 0.0007)),
    )
    direct = Tracked((M_direct, _ratio_metrics(100, 101, False)), sparse=not disputed, disputed=disputed)
    steps = _Steps({
        (37, 38): Tracked((M1, _ratio_metrics(105, 105, True, free_space=0.025))),
        (38, 40): Tracked((M2, _ratio_metrics(196, 196, False))),
    })  # fmt: skip
    out = steps.tracked(37, 40, 9, 0, False, direct).estimate
    assert not isinstance(out, str)
    if disputed:
        np.testing.assert_allclose(out[0], M2 @ M1, atol=1e-15)
        assert out[1].weak and out[1].via == [38] and out[1].free_space == 0.025 and out[1].inliers == 105
    else:
        assert out[0] is M_direct and not out[1].weak and out[1].via == []
    # a weak chain that fits no better than the disputed estimate leaves it
    steps.estimates[(37, 38)] = Tracked((M1, _ratio_metrics(98, 105, True, free_space=0.025)))
    kept = steps.tracked(37, 40, 9, 0, False, direct).estimate
    assert not isinstance(kept, str) and kept[0] is M_direct
