"""The benchmark's true-GT warped start/end errors forgive a body's unobservable turns about its own axis
(ObjectSpec.yaw_symmetries) at the start and at the end pose, and nothing else."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ditto_core.bench import eval as bench_eval
from ditto_core.rigid import rotation_angle
from ditto_core.scenes.spec import ObjectSpec, PartSpec


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    return T


def _tr(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


class _GT(SimpleNamespace):
    def motion(self, a: int, b: int) -> np.ndarray:
        return self.T_cam_object[b] @ np.linalg.inv(self.T_cam_object[a])


def _case(body: ObjectSpec, monkeypatch: pytest.MonkeyPatch):
    """A demo whose object lies (axis along camera x), is stood up (axis along -y, up in OpenCV) and moved;
    the live object is the demo's moved by 5 cm. No secondary object: the end is object-anchored."""
    lying = _tr(0.0, 0.1, 0.8) @ _rot([0, 1, 0], np.pi / 2)
    upright = _tr(0.1, 0.0, 0.8) @ _rot([1, 0, 0], np.pi / 2)
    demo_gt = _GT(T_cam_object=np.stack([lying, lying, upright]), T_cam_secondary=None)
    rel = _tr(0.05, 0.0, 0.0)
    live_gt = _GT(T_cam_object=np.stack([rel @ lying]), T_cam_secondary=None)
    demo = SimpleNamespace(gt=demo_gt, rec_start=0, frames=[1, 2], path="demo")
    live = SimpleNamespace(gt=live_gt, rec_start=0, path="live")
    monkeypatch.setattr(bench_eval, "_bodies", lambda _path: (body, None))
    P_demo = np.stack([lying, upright])  # object frame F = body frame at frames[0]
    W_true = np.stack([rel @ lying, rel @ upright])
    return demo, live, P_demo, W_true, upright, rel


def test_a_spin_about_a_cylinders_axis_at_the_end_is_forgiven(monkeypatch: pytest.MonkeyPatch) -> None:
    roll = ObjectSpec("roll", "manipulated", (PartSpec("cylinder", (0.031, 0.11)),))
    demo, live, P, W, upright, rel = _case(roll, monkeypatch)
    e = bench_eval._warp_errors(demo, live, P, W)
    assert e["rot_end"] < 1e-6 and e["trans_end"] < 1e-9
    # the extracted end pose spun 0.12 rad about the roll's own axis (its body z, now vertical in the camera)
    T_end = rel @ upright
    spin = T_end @ _rot([0, 0, 1], 0.12) @ np.linalg.inv(T_end)
    e = bench_eval._warp_errors(demo, live, P, np.stack([W[0], spin @ W[1]]))
    assert e["rot_end"] < 0.06 and e["trans_end"] < 1e-6  # within the 5 deg sampling of the turns: 0.12 -> <= 0.044


def test_a_tilt_of_the_cylinder_and_any_spin_of_an_asymmetric_body_are_counted(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    roll = ObjectSpec("roll", "manipulated", (PartSpec("cylinder", (0.031, 0.11)),))
    demo, live, P, W, upright, rel = _case(roll, monkeypatch)
    T_end = rel @ upright
    # about a horizontal axis of the upright roll (its body y, the camera's depth axis here); a tilt about its body
    # x could partly be explained by the start's own unobservable spin (about the lying roll's axis, camera x)
    tilt = T_end @ _rot([0, 1, 0], 0.12) @ np.linalg.inv(T_end)
    e = bench_eval._warp_errors(demo, live, P, np.stack([W[0], tilt @ W[1]]))
    assert e["rot_end"] == pytest.approx(0.12, abs=1e-6)
    mug = ObjectSpec(
        "mug",
        "manipulated",
        (PartSpec("cylinder", (0.04, 0.05)), PartSpec("box", (0.01, 0.005, 0.03), pos=(0.05, 0.0, 0.0))),
    )
    demo, live, P, W, upright, rel = _case(mug, monkeypatch)
    T_end = rel @ upright
    spin = T_end @ _rot([0, 0, 1], 0.12) @ np.linalg.inv(T_end)
    e = bench_eval._warp_errors(demo, live, P, np.stack([W[0], spin @ W[1]]))
    assert e["rot_end"] == pytest.approx(0.12, abs=1e-6)


def test_closest_pose_err_picks_the_nearest_candidate() -> None:
    T = _tr(0.1, 0.0, 0.5)
    cands = np.stack([_tr(0.3, 0.0, 0.5), T @ _rot([0, 0, 1], 0.02), _tr(0.1, 0.0, 0.52)])
    r, t = bench_eval._closest_pose_err(T, cands)
    assert r == pytest.approx(rotation_angle(cands[1][:3, :3].T), abs=1e-9) and t == pytest.approx(0.0, abs=1e-12)
