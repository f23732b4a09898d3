"""Extraction and warping end to end on the procedural RGB-D sequence, against its ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.camera import Intrinsics
from ditto_core.correspondence import get_method
from ditto_core.correspondence.base import Correspondences
from ditto_core.documents import TrajDocument, WarpedDocument
from ditto_core.errors import InvalidRecording, TrackingFailed, WarpFailed
from ditto_core.mixing import blend_poses, gaussian_weights, normalized_weights
from ditto_core.recording import MaskKind, Recording, TimeSteps
from ditto_core.rigid import rotation_angle, transform_points
from ditto_core.synthetic import LiveScene, SyntheticSequence, make_live_scene
from ditto_core.trajectory import ExtractConfig, extract_trajectory, hand_position, sample_frames
from ditto_core.warp import WarpConfig, warp_trajectory

from .synth import small_sequence


@pytest.fixture(scope="module")
def traj(seq: SyntheticSequence) -> TrajDocument:
    return extract_trajectory(seq.recording)  # the production default: DIS flow


@pytest.fixture(scope="module")
def live(seq: SyntheticSequence) -> LiveScene:
    # object moved by 10 cm and turned by 20 deg, the secondary moved by 10 cm and turned by 40 deg
    return make_live_scene(
        seq, object_shift=(0.06, -0.08), object_yaw=0.35, secondary_shift=(-0.06, 0.08), secondary_yaw=0.7
    )


def _true_step(seq: SyntheticSequence, fa: int, fb: int) -> np.ndarray:
    return seq.T_cam_body[fb] @ np.linalg.inv(seq.T_cam_body[fa])


def _err(T_est: np.ndarray, T_true: np.ndarray, at: np.ndarray) -> tuple[float, float]:
    """(metres at the point ``at``, radians) between two transforms."""
    d = transform_points(T_est, at[None]) - transform_points(T_true, at[None])
    return float(np.linalg.norm(d)), rotation_angle(T_est[:3, :3].T @ T_true[:3, :3])


@pytest.mark.slow
def test_extraction_matches_ground_truth(seq: SyntheticSequence, traj: TrajDocument) -> None:
    cfg = seq.config
    assert traj.method == "dis" and len(traj.frames) == 11
    assert traj.frames[0] == cfg.t_start and traj.frames[-1] == cfg.t_stop
    assert traj.has_secondary and not traj.warnings
    P = traj.poses()
    np.testing.assert_allclose(P[0][:3, :3], np.eye(3))  # object frame: camera orientation ...
    mask0 = seq.recording.require_mask(MaskKind.OBJECT, traj.frames[0])
    assert mask0.any()
    for k in range(len(traj.frames) - 1):
        fa, fb = traj.frames[k], traj.frames[k + 1]
        et, er = _err(np.asarray(traj.motions[k]), _true_step(seq, fa, fb), P[k][:3, 3])
        assert et < 0.002 and er < 0.01, f"step {k}: {et * 1000:.2f} mm, {er:.4f} rad"
        assert not traj.steps[k].weak and traj.steps[k].inliers > 1000
        np.testing.assert_allclose(P[k + 1], np.asarray(traj.motions[k]) @ P[k], atol=1e-12)  # chaining
    for k, f in enumerate(traj.frames):
        T_true = seq.T_cam_body[f] @ np.linalg.inv(seq.T_cam_body[traj.frames[0]]) @ P[0]
        et, er = _err(P[k], T_true, np.zeros(3))
        assert et < 0.005 and er < 0.03, f"pose {k}: {et * 1000:.2f} mm, {er:.4f} rad"
    # the hand holds the object: about its half-size from the object's centroid
    assert traj.hand_in_object is not None and traj.hand_frame == traj.frames[0]
    assert 0.02 < np.linalg.norm(traj.hand_in_object) < 0.12
    assert set(traj.timings) >= {"load", "correspondences", "fit", "total"}


@pytest.mark.slow
def test_warp_matches_ground_truth(seq: SyntheticSequence, traj: TrajDocument, live: LiveScene) -> None:
    w = warp_trajectory(traj, seq.recording, live.recording, WarpConfig(method="sift", mixing="gaussian"))
    assert w.method == "sift" and w.mixing == "gaussian"
    assert live.T_live_demo_secondary is not None
    P = traj.poses()
    to = np.einsum("ij,tjk->tik", live.T_live_demo_object, P)
    ts = np.einsum("ij,tjk->tik", live.T_live_demo_secondary, P)
    truth = blend_poses(to, ts, gaussian_weights(len(P)))
    W = w.poses()
    for k in (0, len(P) - 1):
        et, er = _err(W[k], truth[k], np.zeros(3))
        assert et < 0.01 and er < 0.05, f"warped pose {k}: {et * 1000:.2f} mm, {er:.4f} rad"
    np.testing.assert_allclose(np.asarray(w.alpha), gaussian_weights(len(P)))
    np.testing.assert_allclose(W[0], np.asarray(w.T_cam_object_object_anchored[0]), atol=1e-12)  # alpha(0) = 1
    assert w.hand_cam is not None and traj.hand_in_object is not None
    h_true = transform_points(live.T_live_demo_object @ P[0], np.array([traj.hand_in_object]))[0]
    assert np.linalg.norm(h_true - np.asarray(w.hand_cam)) < 0.01
    assert w.object_box_live is not None and w.secondary_match is not None
    assert WarpedDocument.model_validate_json(w.model_dump_json()) == w
    # the default, the official code's mixing, ends fully secondary-anchored
    w2 = warp_trajectory(traj, seq.recording, live.recording, WarpConfig(method="sift"))
    assert w2.mixing == "normalized"
    np.testing.assert_allclose(np.asarray(w2.alpha), normalized_weights(len(P)))
    et, er = _err(w2.poses()[-1], ts[-1], np.zeros(3))
    assert et < 0.01 and er < 0.05


class _Few:
    """Wraps a method and keeps only its first ``n`` correspondences (a weak step)."""

    def __init__(self, inner: object, n: int) -> None:
        self.inner, self.n, self.name = inner, n, "few"

    def __call__(self, a: np.ndarray, b: np.ndarray, m: np.ndarray) -> Correspondences:
        c = self.inner(a, b, m)  # type: ignore[operator]
        return c.subset(np.arange(min(self.n, len(c))))


class _Nothing:
    name = "nothing"

    def __call__(self, a: np.ndarray, b: np.ndarray, m: np.ndarray) -> Correspondences:
        return Correspondences.empty()


def _small_sequence() -> SyntheticSequence:
    return small_sequence(seed=3)


def test_weak_steps_are_flagged_not_replaced() -> None:
    seq = _small_sequence()
    doc = extract_trajectory(seq.recording, ExtractConfig(frames=3), matcher=_Few(get_method("dis"), 40))
    assert doc.method == "few"
    assert all(s.weak for s in doc.steps)
    # one warning per weak step (a step may also be tracked with the hand, which adds its own warning)
    assert len([w for w in doc.warnings if "is weak: " in w]) == 2
    for M in doc.motions:  # estimated from the 40 pairs, not identity
        assert not np.allclose(np.asarray(M), np.eye(4), atol=1e-4)


def test_failed_step_raises_or_is_flagged_identity() -> None:
    seq = _small_sequence()
    with pytest.raises(TrackingFailed, match=r"step 0 \(frames 2 -> 4\): only 0 correspondences.*mark frame 4 bad"):
        extract_trajectory(seq.recording, ExtractConfig(frames=3), matcher=_Nothing())
    doc = extract_trajectory(seq.recording, ExtractConfig(frames=3, on_failure="identity"), matcher=_Nothing())
    assert all(s.weak and s.inliers == 0 for s in doc.steps)
    assert any("motion set to identity and flagged weak" in w for w in doc.warnings)


def test_bad_frames_and_missing_masks() -> None:
    seq = _small_sequence()
    doc = extract_trajectory(seq.recording, ExtractConfig(frames=3), bad_frames=[4])
    assert doc.frames == [2, 5, 6] and doc.bad_frames == [4]
    assert "sampled frame 4 is bad; using frame 5 instead" in doc.warnings
    rec = seq.recording
    no_masks = Recording(
        rec.intrinsics, rec.num_frames, rec.time_steps, rec.load_rgb, rec.load_depth, lambda k, i: None, "<nomask>"
    )
    with pytest.raises(InvalidRecording, match=r"<nomask>: no object mask for frame 2"):
        extract_trajectory(no_masks, ExtractConfig(frames=3))


def test_warp_fails_clearly_without_matches() -> None:
    seq = _small_sequence()
    doc = extract_trajectory(seq.recording, ExtractConfig(frames=3))
    live = make_live_scene(seq)
    with pytest.raises(WarpFailed, match=r"object: demo frame 0 -> live frame 0: only 0 correspondences"):
        # the matcher alone (the tabletop registration would transfer it: tests/core/test_warp_registration.py)
        warp_trajectory(doc, seq.recording, live.recording, WarpConfig(registration="off"), matcher=_Nothing())


def test_sample_frames_rules() -> None:
    ts = TimeSteps(t_start=10, t_stop=20)
    assert sample_frames(30, ts, 11)[0] == list(range(10, 21))
    assert sample_frames(30, ts, 3)[0] == [10, 15, 20]
    frames, warns = sample_frames(30, ts, 3, bad_frames=[15, 16])
    assert frames == [10, 17, 20] and warns == ["sampled frame 15 is bad; using frame 17 instead"]
    frames, _ = sample_frames(30, ts, 3, bad_frames=[20])  # the last is bad: the previous good frame
    assert frames == [10, 15, 19]
    frames, _ = sample_frames(30, TimeSteps(10, 20, redirect={15: 16}), 3)
    assert frames == [10, 16, 20]
    assert sample_frames(5, TimeSteps(), 3)[0] == [0, 2, 4]
    frames, warns = sample_frames(30, TimeSteps(10, 12), 5)  # fewer frames than asked
    assert frames == [10, 11, 12] and "only 3 of 5 frames could be sampled" in warns
    with pytest.raises(InvalidRecording, match="fewer than 2 good frames"):
        sample_frames(30, TimeSteps(10, 11), 2, bad_frames=[10, 11])
    with pytest.raises(InvalidRecording, match=r"t_start=3, t_stop=40 are not a valid range for 30 frames"):
        sample_frames(30, TimeSteps(3, 40), 2)


def test_hand_position_grows_window_until_valid_depth() -> None:
    K = Intrinsics(100.0, 100.0, 20.0, 20.0, 41, 41)
    depth = np.full((41, 41), 0.5, np.float32)
    depth[15:26, 15:26] = np.nan  # no depth around the hand centre (20, 20)
    hand = np.zeros((41, 41), bool)
    hand[10:31, 10:31] = True
    p, r = hand_position(hand, depth, K)
    assert r == 6 and p is not None
    assert p[2] == pytest.approx(0.5)
    assert abs(p[0]) < 0.01 and abs(p[1]) < 0.01  # symmetric window around the centre
    p, r = hand_position(hand, np.full((41, 41), np.nan, np.float32), K)
    assert p is None and r == -1


def test_icp_refinement_option_keeps_steps_accurate() -> None:
    seq = _small_sequence()
    doc = extract_trajectory(seq.recording, ExtractConfig(frames=3, icp_refine=True, icp_max_distance=0.005))
    assert doc.config["icp_refine"] is True
    P = doc.poses()
    for k in range(2):
        fa, fb = doc.frames[k], doc.frames[k + 1]
        et, er = _err(np.asarray(doc.motions[k]), _true_step(seq, fa, fb), P[k][:3, 3])
        assert et < 0.003 and er < 0.02, f"step {k}: {et * 1000:.2f} mm, {er:.4f} rad"


def test_sparse_flow_is_retracked_through_intermediate_frames() -> None:
    """A step whose correspondences cover less than min_flow_coverage of the object's pixels (here: a matcher
    keeping 150 pairs; enough inliers, so not weak) is re-estimated through the intermediate frames; with the
    check off it stays a direct step."""
    seq = _small_sequence()
    few = _Few(get_method("dis"), 150)
    mask_px = int(seq.recording.require_mask(MaskKind.OBJECT, 2).sum())
    assert 0.2 * mask_px > 150  # the test's premise: 150 pairs are under 20 % of the object
    on = extract_trajectory(seq.recording, ExtractConfig(frames=3, min_flow_coverage=0.2), matcher=few)
    off = extract_trajectory(seq.recording, ExtractConfig(frames=3, min_flow_coverage=0.0), matcher=few)
    assert on.frames == off.frames == [2, 4, 6]
    assert [s.via for s in on.steps] == [[3], [5]] and not any(s.weak for s in on.steps)
    assert sum("was tracked through frames" in w for w in on.warnings) == 2
    assert [s.via for s in off.steps] == [[], []]
    # the re-tracked steps chain the sub-steps' motions: still the true motion
    P = on.poses()
    for k, (fa, fb) in enumerate([(2, 4), (4, 6)]):
        et, er = _err(P[k + 1] @ np.linalg.inv(P[k]), _true_step(seq, fa, fb), P[k][:3, 3])
        assert et < 0.003 and er < 0.02, (k, et, er)
