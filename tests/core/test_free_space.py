"""The free-space check of a step's motion (ditto_core.free_space) and the extraction's use of it."""

from __future__ import annotations

import numpy as np
import pytest

import ditto_core.extract_steps as extract_steps
from ditto_core.camera import Intrinsics
from ditto_core.free_space import free_space_violation
from ditto_core.recording import MaskKind
from ditto_core.rigid import RigidFit, rotation_angle
from ditto_core.synthetic import SyntheticSequence, pose
from ditto_core.trajectory import ExtractConfig, extract_trajectory

K = Intrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)


def _scene(x0: int) -> tuple[np.ndarray, np.ndarray]:
    """Depth (240, 320) of a wall at 1.0 m with a 40 px square patch at 0.8 m whose left edge is at column x0,
    and the patch's mask."""
    depth = np.full((240, 320), 1.0, np.float32)
    mask = np.zeros((240, 320), bool)
    mask[100:140, x0 : x0 + 40] = True
    depth[mask] = 0.8
    return depth, mask


def _shift(dx_px: int) -> np.ndarray:
    """The motion that moves a point at 0.8 m depth by dx_px pixels to the right."""
    return pose(t=(dx_px * 0.8 / K.fx, 0.0, 0.0))


def test_the_true_motion_leaves_no_point_in_free_space_and_a_wrong_one_does() -> None:
    da, ma = _scene(100)
    db, mb = _scene(160)  # the patch moved 60 px (16 cm at 0.8 m) to the right
    assert free_space_violation(da, ma, _shift(60), db, mb, K) == 0.0
    # no motion at all: every point stays where frame b sees the wall 20 cm behind it
    assert free_space_violation(da, ma, np.eye(4), db, mb, K) == 1.0
    # half-way: columns 130-169, of which 130-156 land on the wall (the moved patch, grown by 3 px, starts at 157)
    assert free_space_violation(da, ma, _shift(30), db, mb, K) == pytest.approx(27 / 40, abs=0.01)
    # the masks' boundary error: 3 px off is forgiven by the dilation, not by none
    assert free_space_violation(da, ma, _shift(57), db, mb, K) == 0.0
    assert free_space_violation(da, ma, _shift(57), db, mb, K, dilation=0) > 0.05


def test_an_occluder_in_front_is_no_evidence_against_the_motion() -> None:
    da, ma = _scene(100)
    db, mb = _scene(160)
    db[90:150, 150:210] = 0.5  # a hand in front of the moved patch, outside its (visible) mask
    mb[90:150, 150:210] = False
    assert free_space_violation(da, ma, _shift(60), db, mb, K) == 0.0
    # ... while the same hand does not excuse a motion that leaves the patch in front of the wall
    assert free_space_violation(da, ma, np.eye(4), db, mb, K) == 1.0


def test_points_outside_the_image_or_without_depth_are_no_evidence() -> None:
    da, ma = _scene(100)
    db, mb = _scene(160)
    assert free_space_violation(da, ma, _shift(400), db, mb, K) == 0.0  # all beyond the right border
    assert free_space_violation(da, ma, np.eye(4), np.zeros_like(db), mb, K) == 0.0  # no valid depth in b
    assert free_space_violation(da, np.zeros_like(ma), np.eye(4), db, mb, K) == 0.0  # no points in a


def test_the_true_steps_of_a_rendered_demonstration_leave_no_point_in_free_space(seq: SyntheticSequence) -> None:
    rec = seq.recording
    for a in range(rec.time_steps.t_start, rec.time_steps.t_stop):
        M = _true_motion(seq, a, a + 1)
        allowed = rec.require_mask(MaskKind.OBJECT, a + 1) | rec.require_mask(MaskKind.HAND, a + 1)
        v = free_space_violation(rec.depth(a), rec.require_mask(MaskKind.OBJECT, a), M, rec.depth(a + 1), allowed,
                                 rec.intrinsics)  # fmt: skip
        assert v < 0.01, (a, v)


def _true_motion(seq: SyntheticSequence, a: int, b: int) -> np.ndarray:
    """The object's true motion T_b_a (4, 4, camera frame) from frame a to frame b."""
    return seq.T_cam_body[b] @ np.linalg.inv(seq.T_cam_body[a])


def _with_a_false_direct_fit(monkeypatch: pytest.MonkeyPatch, seq: SyntheticSequence, a: int, b: int) -> None:
    """Make the step a -> b return a confident but wrong fit (its translation dropped, every correspondence an
    inlier), as a consistent false flow match of an untextured object does; every other pair (the intermediate
    frames) is estimated for real."""
    real = extract_steps.estimate_motion
    rgb_a, rgb_b = seq.recording.rgb(a), seq.recording.rgb(b)

    def fake(method, ra, da, mask_a, rb, *args, **kwargs):  # type: ignore[no-untyped-def]
        fit, n, tt, extra = real(method, ra, da, mask_a, rb, *args, **kwargs)
        if np.array_equal(ra, rgb_a) and np.array_equal(rb, rgb_b):
            T = fit.T_b_a.copy()
            T[:3, 3] = 0.0
            fit, n = RigidFit(T_b_a=T, inliers=np.ones(n, bool), rmse=fit.rmse), n
        return fit, n, tt, extra

    monkeypatch.setattr(extract_steps, "estimate_motion", fake)


def test_a_step_the_depth_contradicts_is_re_tracked_through_the_intermediate_frames(
    seq: SyntheticSequence, monkeypatch: pytest.MonkeyPatch
) -> None:
    rec = seq.recording
    cfg = ExtractConfig(frames=3)
    real = extract_trajectory(rec, ExtractConfig(frames=3, max_free_space_violation=None))
    a, b = real.frames[0], real.frames[1]
    _with_a_false_direct_fit(monkeypatch, seq, a, b)

    def first_step_error(doc) -> tuple[float, float]:  # type: ignore[no-untyped-def]
        true, M = _true_motion(seq, a, b), np.asarray(doc.motions[0])
        return rotation_angle(M[:3, :3] @ true[:3, :3].T), float(np.linalg.norm(M[:3, 3] - true[:3, 3]))

    off = extract_trajectory(rec, ExtractConfig(frames=3, max_free_space_violation=None))
    assert first_step_error(off)[1] > 0.03 and off.steps[0].via == []  # without the check the false fit is kept

    doc = extract_trajectory(rec, cfg)
    assert doc.steps[0].via, doc.warnings  # with it, re-tracked through the intermediate frames
    assert cfg.max_free_space_violation is not None and doc.steps[0].free_space <= cfg.max_free_space_violation
    rot, trans = first_step_error(doc)
    assert rot < 0.01 and trans < 0.003, (rot, trans)
    assert any("tracked through frames" in w for w in doc.warnings)
