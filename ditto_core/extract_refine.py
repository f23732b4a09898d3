"""How trajectory extraction drives the direct refinement (:func:`~ditto_core.direct_alignment.refine_motion_direct`):
its keyword arguments for an object region of a given size, the usable pixels of a region, the hand-slip gate
(whether the hand's own motion agrees with the object's, before the hand may support it), and
:func:`refine_step`, the refinement of one step's flow estimate with its acceptance tests. Used by
:mod:`ditto_core.extract_steps`; the helpers are re-exported by :mod:`ditto_core.trajectory`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ditto_core.camera import Intrinsics, lift_depth
from ditto_core.direct_alignment import motion_change, photometric_agreement, refine_motion_direct
from ditto_core.extract_config import ExtractConfig
from ditto_core.rigid import rotation_angle

__all__ = ["core_pixels", "gray_image", "refine_stop", "refine_options", "hand_slip", "refine_step"]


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


class _StepRefinement:
    """The refinement attempts of one step: the flow + RANSAC motion ``M`` (4, 4, a -> b, camera frame) and both
    frames as (H, W) uint8 grey and (H, W) metres depth; ``centre`` (3,), metres: where rotation and translation
    changes are measured (the tracked region's centroid in frame a)."""

    def __init__(
        self, cfg: ExtractConfig, K: Intrinsics, M: np.ndarray, gray_a: np.ndarray, depth_a: np.ndarray,
        gray_b: np.ndarray, depth_b: np.ndarray, centre: np.ndarray, seed: int, timings: dict[str, float],
    ) -> None:  # fmt: skip
        self.cfg, self.K, self.M, self.seed, self.timings = cfg, K, M, seed, timings
        self.ga, self.da, self.gb, self.db = gray_a, depth_a, gray_b, depth_b
        self.centre = centre

    def attempt(
        self, ma: np.ndarray, mb: np.ndarray, support: dict[str, Any] | None = None, *,
        check: tuple[np.ndarray, np.ndarray],
    ) -> np.ndarray | None:  # fmt: skip
        """The refinement on the masks ``ma``/``mb`` (with the hand as ``support``) if it passes the divergence guard
        and the held-out check on ``check`` (masks of a and b); M when the region is too small to refine, None when
        it is rejected."""
        cfg, M = self.cfg, self.M
        t = time.perf_counter()
        opts = refine_options(cfg, int(np.count_nonzero(ma)))  # ma: the object's own mask (any hand: support)
        ref = refine_motion_direct(
            self.ga, self.da, ma, self.gb, self.db, mb, self.K, M, seed=self.seed, **(support or {}), **opts
        )
        self.timings["refine"] += time.perf_counter() - t
        if ref.pixels < cfg.refine_min_pixels or ref.used < cfg.refine_min_pixels // 2:
            return M
        dr, dt = motion_change(ref.T_b_a, M, self.centre)
        if dr > cfg.refine_max_rotation or dt > cfg.refine_max_translation:
            return None
        if cfg.refine_validate:
            ca, cb = check
            (c0, c1), _ = photometric_agreement(
                self.ga, self.da, ca, self.gb, cb, self.K, [M, ref.T_b_a], exclude=ref.sample
            )
            if not (1.0 - c1) <= cfg.refine_validate_slack * (1.0 - c0):  # held-out pixels agree less (or NaN)
                return None
        return ref.T_b_a

    def with_hand(
        self, ma: np.ndarray, mb: np.ndarray, hands: tuple[np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """The object (masks in a and b) with the hand holding it (``hands``: its masks in a and b) at full weight:
        the hand's pixels join the point-to-plane term like the object's and the photometric term at
        ``cfg.refine_hand_photometric`` (1: simply the object and hand masks' union)."""
        ha, hb = hands
        if self.cfg.refine_hand_photometric == 1.0:
            return ma | ha, mb | hb, {}
        sup = {"support_a": ha, "support_b": hb, "support_weight": 1.0}
        return ma, mb, {**sup, "support_photometric": self.cfg.refine_hand_photometric}


def refine_step(
    cfg: ExtractConfig, K: Intrinsics, T_b_a: np.ndarray, rgb_a: np.ndarray, depth_a: np.ndarray, mask_a: np.ndarray,
    rgb_b: np.ndarray, depth_b: np.ndarray, mask_b: np.ndarray, seed: int, *,
    hands: tuple[np.ndarray, np.ndarray] | None, tracked_with_hand: bool, timings: dict[str, float],
) -> np.ndarray | None:  # fmt: skip
    """The direct refinement of one step's motion ``T_b_a`` (4, 4), camera frame, a -> b: the refined motion,
    ``T_b_a`` itself when the region is too small to refine, None when every refinement was rejected (the step is
    disputed: flow and images disagree). A rejected refinement of the object alone is retried with the hand.

    Args:
        rgb_a, rgb_b: (H, W, 3) uint8; depth_a, depth_b: (H, W) metres; mask_a, mask_b: (H, W) bool, the tracked
            region (the object, or the object and the hand when the step was tracked with it).
        hands: the (H, W) bool hand masks of both frames when both show one (and ``cfg.min_object_pixels`` > 0),
            else None.
        tracked_with_hand: the step was tracked on object and hand (asked for, or the object nearly hidden).
        timings: ``"refine"`` and ``"hand_gate"`` get the seconds spent here.
    """
    ma, mb = mask_a, mask_b
    pts, _ = lift_depth(depth_a, K, ma)
    if len(pts) == 0:
        return T_b_a
    ga, gb = gray_image(rgb_a), gray_image(rgb_b)
    step = _StepRefinement(cfg, K, T_b_a, ga, depth_a, gb, depth_b, pts.mean(axis=0), seed, timings)
    hand = cfg.refine_with_hand and hands is not None  # the hand may still join (support, fallback)
    check = (ma, mb)
    support: dict[str, Any] | None = None
    if tracked_with_hand and cfg.refine_hand_photometric != 1.0 and hands is not None:
        # the hand's pixels become the full-weight support of the object's (photometric: refine_hand_photometric)
        ha, hb = hands
        if core_pixels(ma) < cfg.refine_min_pixels:
            return T_b_a
        ma, mb, support = step.with_hand(ma & ~ha, mb & ~hb, hands)
        hand = False
    elif core_pixels(ma) < cfg.refine_min_pixels:
        if not hand or hands is None:
            return T_b_a
        # too little of the object shows: refine on the object and the hand holding it (rigid in the grasp)
        ha, hb = hands
        check = (ma | ha, mb | hb)
        hand = False
        if core_pixels(check[0]) < cfg.refine_min_pixels:
            return T_b_a
        ma, mb, support = step.with_hand(ma, mb, hands)
    elif hand and hands is not None and cfg.refine_hand_support > 0:
        # the hand holding the object joins with a small weight: it decides what the object's own pixels leave
        # unobserved (a plain ring's or a streaked roll's turn about its axis), hardly anything else
        ha, hb = hands
        support = {"support_a": ha, "support_b": hb, "support_weight": cfg.refine_hand_support}
    out = step.attempt(ma, mb, support, check=check)
    gate = cfg.refine_hand_gate
    if support and hand and hands is not None and out is not None and out is not T_b_a and gate is not None:
        # the support assumes a rigid grasp: keep it only where the hand's own motion agrees with the result
        ha, hb = hands
        t = time.perf_counter()
        slip = hand_slip(ga, depth_a, ha, gb, depth_b, hb, K, out, seed, cfg)
        timings["hand_gate"] += time.perf_counter() - t
        if not slip <= gate:  # the hand moved otherwise (or showed too little to tell)
            out = step.attempt(ma, mb, check=(ma, mb))
            hand = False  # nor is it a rigid extension of the object for the fallback below
    if out is None and hand and hands is not None and cfg.refine_hand_fallback:
        # checked on the object's own pixels: the (textureless, maybe not rigid) hand must not dilute the check
        out = step.attempt(*step.with_hand(ma, mb, hands), check=(ma, mb))
    return out
