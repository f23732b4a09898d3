"""Rigid fits: Arun/SVD, RANSAC under outliers and noise, reflection safety, ICP refinement."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ditto_core.camera import Intrinsics, lift_pixels, project_points
from ditto_core.errors import TrackingFailed
from ditto_core.rigid import fit_rigid_ransac, kabsch, refine_icp, rotation_angle, transform_points


def _random_T(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * 0.4).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 0.1
    return T


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ransac_recovers_known_transform_with_outliers_and_noise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    T = _random_T(rng)
    n = 20000  # about the masked pixels of a hand-sized object at 0.7 m
    a = rng.uniform(-0.06, 0.06, (n, 3)) + [0.0, 0.0, 0.7]
    b = transform_points(T, a) + rng.normal(scale=0.002, size=a.shape)  # 2 mm noise per axis
    out = rng.random(n) < 0.3  # 30 % outliers
    b[out] = transform_points(T, a[out]) + rng.uniform(-0.1, 0.1, (int(out.sum()), 3))
    a[rng.random(n) < 0.02] = np.nan  # some invalid depth
    fit = fit_rigid_ransac(a, b, seed=seed)
    # translation error where it matters, at the object (T's translation alone has a 0.7 m lever arm)
    c = np.nanmean(a, axis=0)
    assert np.linalg.norm(transform_points(fit.T_b_a, c) - transform_points(T, c)) < 1e-3
    assert np.degrees(rotation_angle(fit.T_b_a[:3, :3].T @ T[:3, :3])) < 0.1
    assert fit.inliers.shape == (n,)
    # inliers are (nearly) the clean pairs; the 5 mm threshold cuts the noise tail of |N(0, 2 mm I3)|
    clean = ~out & np.isfinite(a[:, 0])
    assert fit.inliers[~clean].mean() < 0.01
    assert 0.6 < fit.inliers[clean].mean() < 0.95
    assert 0.001 < fit.rmse < 0.005
    assert abs(np.linalg.det(fit.T_b_a[:3, :3]) - 1) < 1e-9


def test_kabsch_exact_and_reflection_safe() -> None:
    rng = np.random.default_rng(3)
    T = _random_T(rng)
    a = rng.normal(size=(50, 3))
    np.testing.assert_allclose(kabsch(a, transform_points(T, a)), T, atol=1e-10)
    # A mirrored point set: the unconstrained least-squares "rotation" would be a reflection (det -1).
    mirrored = a * np.array([1.0, 1.0, -1.0])
    R = kabsch(a, mirrored)[:3, :3]
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-10)
    # Planar (degenerate in one direction) point sets must give a proper rotation too.
    planar = np.c_[rng.normal(size=(20, 2)), np.zeros(20)]
    Tp = kabsch(planar, transform_points(T, planar))
    np.testing.assert_allclose(Tp, T, atol=1e-9)


def test_ransac_too_few_points_raises() -> None:
    a = np.array([[0.0, 0, 1], [np.nan, 0, 1], [1, 0, 1]])
    with pytest.raises(TrackingFailed, match=r">= 3 correspondences with valid depth, got 2"):
        fit_rigid_ransac(a, a)


def test_lifting_round_trip() -> None:
    K = Intrinsics(600.0, 610.0, 320.5, 240.25, 640, 480)
    rng = np.random.default_rng(4)
    uv = rng.uniform([0, 0], [640, 480], (200, 2))
    z = rng.uniform(0.3, 2.0, 200)
    z[:5] = [0.0, np.nan, np.inf, -1.0, 0.0]
    p = lift_pixels(uv, z, K)
    assert np.isnan(p[:5]).all(), "invalid depth lifts to NaN"
    np.testing.assert_allclose(project_points(p[5:], K), uv[5:], atol=1e-9)
    np.testing.assert_allclose(p[5:, 2], z[5:])


def test_icp_refines_a_perturbed_start() -> None:
    rng = np.random.default_rng(5)
    # a textured-free but non-symmetric cloud: points on three faces of a box
    pts = np.concatenate(
        [
            np.c_[rng.uniform(0, 0.1, 800), rng.uniform(0, 0.06, 800), np.zeros(800)],
            np.c_[np.zeros(800), rng.uniform(0, 0.06, 800), rng.uniform(0, 0.04, 800)],
            np.c_[rng.uniform(0, 0.1, 800), np.zeros(800), rng.uniform(0, 0.04, 800)],
        ]
    )
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.02, -0.03, 0.05]).as_matrix()
    T[:3, 3] = [0.004, -0.003, 0.002]
    fit = refine_icp(pts, transform_points(T, pts), np.eye(4), max_distance=0.02, iterations=60)
    assert np.linalg.norm(fit.T_b_a[:3, 3] - T[:3, 3]) < 5e-4
    assert rotation_angle(fit.T_b_a[:3, :3].T @ T[:3, :3]) < 0.005
    assert fit.inlier_ratio > 0.95
