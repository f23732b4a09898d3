"""The named parts of extract_trajectory: the per-step quality gate (accept_step), the chaining of motions
(chain_motions) and what a step's estimate carries (extract_steps.Tracked)."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.documents import StepMetrics
from ditto_core.errors import TrackingFailed
from ditto_core.extract_steps import Tracked, is_good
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
