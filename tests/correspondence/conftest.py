"""Synthetic image pairs with a known warp: a textured object over a textured, static background."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest


def texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """(H, W, 3) uint8 multi-scale blurred-noise colour texture (sharp enough for flow and keypoints)."""
    acc = np.zeros((h, w, 3), np.float64)
    for sigma, weight in ((1.0, 0.5), (3.0, 1.0), (8.0, 1.0)):
        noise = rng.standard_normal((h, w, 3))
        acc += weight * cv2.GaussianBlur(noise, (0, 0), sigma) * sigma
    acc -= acc.min()
    acc /= acc.max()
    return (acc * 255).astype(np.uint8)


@dataclass(frozen=True)
class Pair:
    image_a: np.ndarray
    image_b: np.ndarray
    mask_a: np.ndarray
    mask_b: np.ndarray
    A: np.ndarray  # (2, 3) affine, a's pixels -> b's pixels for object points

    def true_b(self, points_a: np.ndarray) -> np.ndarray:
        return points_a @ self.A[:, :2].T + self.A[:, 2]


def make_pair(
    *,
    seed: int = 0,
    size: tuple[int, int] = (320, 240),
    shift: tuple[float, float] = (4.3, -2.7),
    angle_deg: float = 0.0,
    radius: float = 60.0,
    occlude_right: bool = False,
) -> Pair:
    """Image a: a disk of object texture at the centre; b: the object moved by a rotation about its
    centre plus ``shift``; background identical. ``occlude_right`` paints a flat grey block over the right
    half of the object in b (a 'hand' with its own texture)."""
    rng = np.random.default_rng(seed)
    w, h = size
    bg = texture(rng, h, w)
    obj = texture(rng, h, w)
    cx, cy = w / 2, h / 2
    yy, xx = np.mgrid[0:h, 0:w]
    mask_a = (xx - cx) ** 2 + (yy - cy) ** 2 <= radius**2
    A = cv2.getRotationMatrix2D((cx, cy), angle_deg, 1.0)
    A[:, 2] += shift
    obj_b = cv2.warpAffine(obj, A, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    mask_b = cv2.warpAffine(mask_a.astype(np.uint8), A, (w, h), flags=cv2.INTER_NEAREST) > 0
    image_a = np.where(mask_a[..., None], obj, bg)
    image_b = np.where(mask_b[..., None], obj_b, bg)
    if occlude_right:
        hand = texture(rng, h, w)
        cover = mask_b & (xx >= cx + shift[0])
        image_b = np.where(cover[..., None], hand, image_b)
    return Pair(image_a, image_b, mask_a, mask_b, A)


@pytest.fixture(scope="session")
def shift_pair() -> Pair:
    return make_pair()


@pytest.fixture(scope="session")
def rotated_pair() -> Pair:
    return make_pair(seed=1, angle_deg=40.0, shift=(20.0, 10.0))
