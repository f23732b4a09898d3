"""max_tilt_deg: how far a trajectory tilts the object decides whether edge contacts are allowed."""

import numpy as np
import pytest

from ditto_core.sim.object_motion import max_tilt_deg


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _poses(axis: np.ndarray, angles: np.ndarray, R0: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(angles), 1, 1))
    for i, t in enumerate(angles):
        T[i, :3, :3] = _rot(axis, t) @ R0
        T[i, :3, 3] = [0.4, 0.1 * i, 0.2]
    return T


def test_a_pour_tilts_and_a_turn_about_the_vertical_does_not() -> None:
    R0 = _rot(np.array([0.3, -0.2, 1.0]), 0.7)  # the object's own frame is not aligned with the world
    pour = _poses(np.array([1.0, 1.0, 0.0]), np.linspace(0, np.deg2rad(110), 12), R0)
    assert max_tilt_deg(pour) == pytest.approx(110.0, abs=1e-6)
    back = _poses(np.array([0.0, 1.0, 0.0]), np.deg2rad([0, 40, 80, 20]), R0)  # the maximum, not the end
    assert max_tilt_deg(back) == pytest.approx(80.0, abs=1e-6)
    door = _poses(np.array([0.0, 0.0, 1.0]), np.linspace(0, 1.2, 8), R0)
    assert max_tilt_deg(door) == pytest.approx(0.0, abs=1e-6)
    assert max_tilt_deg(door[:1]) == pytest.approx(0.0, abs=1e-6)
