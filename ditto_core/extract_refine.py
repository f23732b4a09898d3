"""How trajectory extraction drives the direct refinement (:func:`~ditto_core.direct_alignment.refine_motion_direct`):
its keyword arguments for an object region of a given size, the usable pixels of a region, and the hand-slip gate
(whether the hand's own motion agrees with the object's, before the hand may support it). Used by
:func:`ditto_core.trajectory.extract_trajectory`; re-exported there.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.direct_alignment import refine_motion_direct
from ditto_core.extract_config import ExtractConfig
from ditto_core.rigid import rotation_angle

__all__ = ["core_pixels", "gray_image", "refine_stop", "refine_options", "hand_slip"]


def core_pixels(mask: np.ndarray, erode: int = 2) -> int:
    """Pixels of ``mask`` left after an erosion by ``erode`` px (what the direct refinement can use)."""
    import cv2

    k = np.ones((2 * erode + 1, 2 * erode + 1), np.uint8)
    return int(np.count_nonzero(cv2.erode(mask.astype(np.uint8), k)))


def gray_image(rgb: np.ndarray) -> np.ndarray:
    """(H, W) uint8 grey of an (H, W, 3) RGB image."""
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)


def refine_stop(cfg: ExtractConfig) -> dict[str, float]:
    """The direct refinement's stopping thresholds of ``cfg`` (keyword arguments of refine_motion_direct)."""
    return {"stop_rotation": cfg.refine_stop_rotation, "stop_translation": cfg.refine_stop_translation}


def refine_options(cfg: ExtractConfig, region_pixels: int) -> dict[str, Any]:
    """Keyword arguments of refine_motion_direct for an object region of ``region_pixels`` pixels in frame a (its
    mask; a hand joining as support is not counted):
    the stopping thresholds, at most ``cfg.refine_large_pixels`` sampled pixels (never fewer than
    ``cfg.refine_min_pixels``) above ``cfg.refine_large_above``, then ``cfg.refine_options`` (which win)."""
    opts: dict[str, Any] = refine_stop(cfg)
    if cfg.refine_large_above is not None and region_pixels > cfg.refine_large_above:
        opts["max_pixels"] = max(cfg.refine_large_pixels, cfg.refine_min_pixels)  # fewer: "too small"
    return {**opts, **dict(cfg.refine_options)}


def hand_slip(
    gray_a: np.ndarray, depth_a: np.ndarray, hand_a: np.ndarray, gray_b: np.ndarray, depth_b: np.ndarray,
    hand_b: np.ndarray, K: Intrinsics, T_b_a: np.ndarray, seed: int, cfg: ExtractConfig,
) -> float:  # fmt: skip
    """How far (rad) the hand's own motion a -> b is from ``T_b_a`` (the object's, camera frames): the hand's
    pixels alone refined directly from ``T_b_a`` (:func:`refine_motion_direct`, at most
    ``cfg.refine_hand_gate_pixels`` pixels) and the rotation between the two; inf when the
    hand shows fewer than ``cfg.refine_min_pixels // 2`` usable pixels (nothing to tell).

    Args:
        gray_a, gray_b: (H, W) grey images; depth_a, depth_b: (H, W) metres; hand_a, hand_b: (H, W) bool hand
            masks; K: the camera; T_b_a: (4, 4) the object's motion a -> b; seed: the pixel subset's seed."""
    opts = {**refine_stop(cfg), **dict(cfg.refine_options), "max_pixels": cfg.refine_hand_gate_pixels}
    ref = refine_motion_direct(gray_a, depth_a, hand_a, gray_b, depth_b, hand_b, K, T_b_a, seed=seed, **opts)
    if ref.used < cfg.refine_min_pixels // 2:
        return float("inf")
    return rotation_angle(ref.T_b_a[:3, :3] @ np.asarray(T_b_a)[:3, :3].T)
