"""SIFT keypoints (Lowe 2004) with the ratio test and a mutual nearest-neighbour check.

The dependency-free fallback matcher (OpenCV only): global, so it survives large rotations and
translations between a demonstration and a live view, but sparse. Keypoints of image a are detected
inside ``mask_a`` only (the mask is passed to the detector), matching the paper's mask-filtered
correspondences (Sec. III-A).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ditto_core.correspondence._common import check_inputs, check_positive, to_gray
from ditto_core.correspondence.base import Correspondences
from ditto_core.errors import InvalidConfig

__all__ = ["SiftConfig", "SiftMatcher"]


@dataclass(frozen=True)
class SiftConfig:
    """Options of :class:`SiftMatcher`."""

    # Most keypoints per image (0 = OpenCV's unlimited); 4000 keeps a 640x480 pair around 0.1-0.2 s.
    max_keypoints: int = 4000
    # Lowe's ratio: best / second-best descriptor distance must be below this (0.8 in Lowe 2004).
    ratio: float = 0.8
    # Also require b's best match of the matched descriptor to be the original a keypoint.
    mutual: bool = True
    # SIFT contrast threshold (OpenCV default 0.04); lower finds more keypoints on weak texture.
    contrast_threshold: float = 0.02

    def __post_init__(self) -> None:
        if int(self.max_keypoints) != self.max_keypoints or self.max_keypoints < 0:
            raise InvalidConfig(f"max_keypoints must be an integer >= 0, got {self.max_keypoints!r}")
        if not 0.0 < self.ratio <= 1.0:
            raise InvalidConfig(f"ratio must be in (0, 1], got {self.ratio!r}")
        check_positive("contrast_threshold", self.contrast_threshold)


class SiftMatcher:
    """SIFT + ratio test + mutual check as a :class:`~ditto_core.correspondence.base.CorrespondenceMethod`."""

    name = "sift"

    def __init__(self, config: SiftConfig | None = None) -> None:
        self.config = config or SiftConfig()

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray) -> Correspondences:
        """Matches from keypoints inside ``mask_a`` to keypoints anywhere in image b.

        Args:
            image_a, image_b: (H, W, 3) uint8 RGB (sizes may differ).
            mask_a: (H_a, W_a) bool.

        Returns:
            Correspondences with sub-pixel keypoint coordinates and ``confidence = 1 - d1 / d2`` rescaled
            by the ratio threshold to [0, 1] (1 = unambiguous).
        """
        cfg = self.config
        mask = check_inputs(image_a, image_b, mask_a)
        if not mask.any():
            return Correspondences.empty()
        sift = cv2.SIFT.create(nfeatures=cfg.max_keypoints, contrastThreshold=cfg.contrast_threshold)
        kp_a, desc_a = sift.detectAndCompute(to_gray(image_a), mask.astype(np.uint8) * 255)
        kp_b, desc_b = sift.detectAndCompute(to_gray(image_b), None)
        if desc_a is None or desc_b is None or len(kp_a) < 1 or len(kp_b) < 2:
            return Correspondences.empty()
        matcher = cv2.BFMatcher(cv2.NORM_L2)
        knn = matcher.knnMatch(desc_a, desc_b, k=2)
        idx_a, idx_b, ratios = [], [], []
        for pair in knn:
            if len(pair) < 2:
                continue
            best, second = pair
            if second.distance > 0 and best.distance < cfg.ratio * second.distance:
                idx_a.append(best.queryIdx)
                idx_b.append(best.trainIdx)
                ratios.append(best.distance / second.distance)
        if not idx_a:
            return Correspondences.empty()
        ia, ib, r = np.array(idx_a), np.array(idx_b), np.array(ratios)
        if cfg.mutual:
            back = matcher.match(desc_b[ib], desc_a)
            back_idx = np.array([m.trainIdx for m in back])
            keep = back_idx == ia
            ia, ib, r = ia[keep], ib[keep], r[keep]
        points_a = np.array([kp_a[i].pt for i in ia], dtype=np.float64).reshape(-1, 2)
        points_b = np.array([kp_b[i].pt for i in ib], dtype=np.float64).reshape(-1, 2)
        # Keypoints found with the detector mask can still sit a fraction of a pixel off it; enforce the contract.
        h, w = mask.shape
        u = np.clip(np.rint(points_a[:, 0]).astype(int), 0, w - 1)
        v = np.clip(np.rint(points_a[:, 1]).astype(int), 0, h - 1)
        on_mask = mask[v, u]
        confidence = np.clip(1.0 - r / cfg.ratio, 0.0, 1.0) if len(r) else np.zeros((0,))
        return Correspondences(points_a[on_mask], points_b[on_mask], confidence[on_mask])
