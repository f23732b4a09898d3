"""Blending the object-anchored and the secondary-anchored live trajectories (paper Sec. III-B, App. "Combining
Trajectories").

``alpha[t]`` is the weight of the **object-anchored** trajectory at step t; ``1 - alpha[t]`` that of the
secondary-anchored one. Positions are interpolated linearly, rotations by slerp on the geodesic of SO(3).

Two weightings:

- ``gaussian_weights`` (the paper): ``alpha(t) = G(t | 0, sigma (T-1))`` normalised so that ``alpha(0) = 1``,
  i.e. ``exp(-t^2 / (2 (sigma (T-1))^2))``, ``sigma = 1/2``. It ends at ``exp(-1 / (2 sigma^2)) = e^-2 ~ 0.135``,
  so the last pose is still 13.5 % object-anchored.
- ``normalized_weights`` (the official code, ``DITTO/mixing.py``): ``g = G(t | 0, T / scale)`` for t = 0..T-1,
  ``alpha = g / (g + g[::-1])`` with ``scale = 5``: symmetric (``alpha[t] + alpha[T-1-t] = 1``), starts at ~1
  and ends at ~0 (fully secondary-anchored), with a steeper switch around the middle.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ditto_core.errors import InvalidConfig

__all__ = [
    "MixingName",
    "MIXING_NAMES",
    "gaussian_weights",
    "normalized_weights",
    "mixing_weights",
    "slerp_rotation",
    "blend_poses",
    "so3_log",
    "so3_exp",
]

MixingName = Literal["gaussian", "normalized"]
MIXING_NAMES: tuple[str, ...] = ("gaussian", "normalized")


def gaussian_weights(T: int, sigma: float = 0.5) -> np.ndarray:
    """(T,) paper weights ``alpha(t) = exp(-t^2 / (2 (sigma (T-1))^2))`` (alpha(0) = 1, decreasing)."""
    if T < 1:
        raise InvalidConfig(f"need at least one step, got T={T}")
    if not sigma > 0:
        raise InvalidConfig(f"mixing sigma must be > 0, got {sigma!r}")
    if T == 1:
        return np.ones(1)
    t = np.arange(T, dtype=np.float64)
    s = sigma * (T - 1)
    return np.exp(-(t**2) / (2.0 * s * s))


def normalized_weights(T: int, scale: float = 5.0) -> np.ndarray:
    """(T,) official-code weights ``g / (g + g[::-1])`` with ``g = G(t | 0, T / scale)``."""
    if T < 1:
        raise InvalidConfig(f"need at least one step, got T={T}")
    if not scale > 0:
        raise InvalidConfig(f"mixing scale must be > 0, got {scale!r}")
    t = np.arange(T, dtype=np.float64)
    s = T / scale
    # log-domain to avoid 0/0 for long trajectories: alpha = 1 / (1 + g[::-1] / g)
    log_g = -(t**2) / (2.0 * s * s)
    return 1.0 / (1.0 + np.exp(log_g[::-1] - log_g))


def mixing_weights(T: int, mixing: str = "gaussian", *, sigma: float = 0.5, scale: float = 5.0) -> np.ndarray:
    """(T,) object-anchored weights by name: ``"gaussian"`` (paper) or ``"normalized"`` (official code)."""
    if mixing == "gaussian":
        return gaussian_weights(T, sigma)
    if mixing == "normalized":
        return normalized_weights(T, scale)
    raise InvalidConfig(f"unknown mixing {mixing!r}; valid options are {', '.join(MIXING_NAMES)}")


def so3_log(R: np.ndarray) -> np.ndarray:
    """(3,) rotation vector (axis * angle, radians) of a (3, 3) rotation; robust near 0 and pi."""
    R = np.asarray(R, dtype=np.float64)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    angle = float(np.arctan2(0.5 * np.linalg.norm(w), 0.5 * (np.trace(R) - 1.0)))
    if angle < 1e-7:
        return 0.5 * w
    if np.pi - angle < 1e-4:
        # Near pi the antisymmetric part vanishes: the axis is the dominant column of (R + I) / 2.
        B = (R + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(B)))
        axis = B[:, k] / np.sqrt(max(B[k, k], 1e-12))
        if np.dot(axis, w) < 0:
            axis = -axis
        return axis / np.linalg.norm(axis) * angle
    return w * (angle / (2.0 * np.sin(angle)))


def so3_exp(w: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of a (3,) rotation vector (Rodrigues)."""
    w = np.asarray(w, dtype=np.float64).reshape(3)
    angle = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if angle < 1e-9:
        return np.eye(3) + K
    K = K / angle
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def slerp_rotation(R_a: np.ndarray, R_b: np.ndarray, s: float) -> np.ndarray:
    """Geodesic interpolation ``R_a exp(s log(R_a^T R_b))``: ``R_a`` at s = 0, ``R_b`` at s = 1."""
    return np.asarray(R_a, dtype=np.float64) @ so3_exp(s * so3_log(np.asarray(R_a).T @ np.asarray(R_b)))


def blend_poses(poses_a: np.ndarray, poses_b: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Blend two (T, 4, 4) pose sequences with (T,) weights of ``poses_a``.

    Position ``alpha p_a + (1 - alpha) p_b``; rotation by slerp from ``R_a`` towards ``R_b`` by ``1 - alpha``.

    Returns:
        (T, 4, 4) float64 rigid transforms.
    """
    A = np.asarray(poses_a, dtype=np.float64)
    B = np.asarray(poses_b, dtype=np.float64)
    w = np.asarray(alpha, dtype=np.float64).reshape(-1)
    if A.shape != B.shape or A.ndim != 3 or A.shape[1:] != (4, 4) or w.shape[0] != A.shape[0]:
        raise InvalidConfig(
            f"blend_poses needs two (T, 4, 4) sequences and (T,) weights, got {A.shape}, {B.shape}, {w.shape}"
        )
    out = np.tile(np.eye(4), (A.shape[0], 1, 1))
    for i in range(A.shape[0]):
        out[i, :3, :3] = slerp_rotation(A[i, :3, :3], B[i, :3, :3], 1.0 - w[i])
        out[i, :3, 3] = w[i] * A[i, :3, 3] + (1.0 - w[i]) * B[i, :3, 3]
    return out
