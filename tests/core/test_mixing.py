"""Mixing weights (paper and official-code variants) and SE(3) blending on the geodesic."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ditto_core.errors import InvalidConfig
from ditto_core.mixing import (
    blend_poses,
    gaussian_weights,
    mixing_weights,
    normalized_weights,
    slerp_rotation,
    so3_exp,
    so3_log,
)
from ditto_core.rigid import rotation_angle


def test_gaussian_weights_paper_definition() -> None:
    a = gaussian_weights(11, sigma=0.5)
    assert a[0] == 1.0
    assert a[-1] == pytest.approx(np.exp(-2.0)), "G(T-1 | 0, (T-1)/2) / G(0) = e^-2"
    assert np.all(np.diff(a) < 0), "monotonically decreasing"
    # proportional to the normal density N(t | 0, sigma (T-1))
    t = np.arange(11)
    s = 0.5 * 10
    pdf = np.exp(-(t**2) / (2 * s * s)) / (np.sqrt(2 * np.pi) * s)
    np.testing.assert_allclose(a, pdf / pdf[0])


def test_normalized_weights_official_variant() -> None:
    a = normalized_weights(11, scale=5.0)
    assert a[0] == pytest.approx(1.0, abs=1e-3) and a[-1] == pytest.approx(0.0, abs=1e-3)
    assert a[5] == pytest.approx(0.5)
    np.testing.assert_allclose(a + a[::-1], 1.0)
    assert np.all(np.diff(a) < 0)
    # the official formula: g / (g + g[::-1]) with g = N(t | 0, T / scale)
    t = np.arange(11)
    g = np.exp(-((t / (11 / 5.0)) ** 2) / 2)
    np.testing.assert_allclose(a, g / (g + g[::-1]))
    assert np.all(np.isfinite(normalized_weights(500)))


def test_mixing_by_name() -> None:
    np.testing.assert_allclose(mixing_weights(7, "gaussian"), gaussian_weights(7))
    np.testing.assert_allclose(mixing_weights(7, "normalized"), normalized_weights(7))
    with pytest.raises(InvalidConfig, match="valid options are gaussian, normalized"):
        mixing_weights(7, "linear")


def test_so3_log_exp_round_trip_including_near_pi() -> None:
    rng = np.random.default_rng(0)
    for w in [*rng.normal(size=(20, 3)), np.array([np.pi - 1e-6, 0, 0]), np.array([0, 0, 1e-9])]:
        if np.linalg.norm(w) > np.pi:
            w = w / np.linalg.norm(w) * (2 * np.pi - np.linalg.norm(w)) * -1
        R = Rotation.from_rotvec(w).as_matrix()
        np.testing.assert_allclose(so3_exp(so3_log(R)), R, atol=1e-6)


def test_slerp_stays_on_geodesic() -> None:
    rng = np.random.default_rng(1)
    Ra = Rotation.random(random_state=2).as_matrix()
    Rb = Ra @ Rotation.from_rotvec(rng.normal(size=3) * 0.8).as_matrix()
    total = rotation_angle(Ra.T @ Rb)
    for s in np.linspace(0, 1, 9):
        Rs = slerp_rotation(Ra, Rb, s)
        assert rotation_angle(Ra.T @ Rs) == pytest.approx(s * total, abs=1e-9)
        assert rotation_angle(Rs.T @ Rb) == pytest.approx((1 - s) * total, abs=1e-9)
        np.testing.assert_allclose(Rs @ Rs.T, np.eye(3), atol=1e-12)


def test_blend_poses_endpoints_and_positions() -> None:
    rng = np.random.default_rng(2)
    A = np.tile(np.eye(4), (5, 1, 1))
    B = np.tile(np.eye(4), (5, 1, 1))
    for i in range(5):
        A[i, :3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 0.3).as_matrix()
        B[i, :3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 0.3).as_matrix()
        A[i, :3, 3], B[i, :3, 3] = rng.normal(size=3), rng.normal(size=3)
    alpha = np.array([1.0, 0.75, 0.5, 0.25, 0.0])
    out = blend_poses(A, B, alpha)
    np.testing.assert_allclose(out[0], A[0], atol=1e-12)
    np.testing.assert_allclose(out[-1], B[-1], atol=1e-12)
    np.testing.assert_allclose(out[2, :3, 3], 0.5 * (A[2, :3, 3] + B[2, :3, 3]))
    half = rotation_angle(A[2, :3, :3].T @ out[2, :3, :3])
    assert half == pytest.approx(0.5 * rotation_angle(A[2, :3, :3].T @ B[2, :3, :3]))
