"""Input checks and small array helpers shared by the correspondence methods (internal)."""

from __future__ import annotations

import cv2
import numpy as np

from ditto_core.errors import InvalidConfig


def check_inputs(image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray) -> np.ndarray:
    """Validate the ``(image_a, image_b, mask_a)`` contract and return ``mask_a`` as bool.

    Raises:
        ValueError: an image is not (H, W, 3) uint8 or ``mask_a`` is not (H_a, W_a).
    """
    for label, image in (("image_a", image_a), ("image_b", image_b)):
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"{label} must be (H, W, 3) uint8 RGB, got shape {image.shape} dtype {image.dtype}")
    if mask_a.shape != image_a.shape[:2]:
        raise ValueError(f"mask_a must have image_a's shape {image_a.shape[:2]}, got {mask_a.shape}")
    return mask_a.astype(bool, copy=False)


def to_gray(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) uint8 grey."""
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def inside(points: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """(N,) bool: which (N, 2) (u, v) pixel coordinates lie inside an image of ``shape`` (H, W, ...)."""
    h, w = shape[:2]
    return (points[:, 0] >= 0) & (points[:, 0] <= w - 1) & (points[:, 1] >= 0) & (points[:, 1] <= h - 1)


def in_mask(points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N,) bool: which (N, 2) (u, v) coordinates fall (rounded to the nearest pixel) on ``mask``."""
    if len(points) == 0:
        return np.zeros((0,), bool)
    h, w = mask.shape
    u = np.clip(np.rint(points[:, 0]).astype(np.int64), 0, w - 1)
    v = np.clip(np.rint(points[:, 1]).astype(np.int64), 0, h - 1)
    return inside(points, mask.shape) & mask[v, u]


def cap_count(n: int, max_points: int | None, seed: int) -> np.ndarray | None:
    """Sorted indices of a seeded random subset of ``max_points`` out of ``n``, or None when no cap applies."""
    if max_points is None or n <= max_points:
        return None
    return np.sort(np.random.default_rng(seed).choice(n, size=max_points, replace=False))


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    """Raise InvalidConfig unless ``value`` is > 0 (or >= 0 with ``allow_zero``)."""
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise InvalidConfig(f"{name} must be {bound}, got {value!r}")
