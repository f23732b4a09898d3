"""Dense correspondences from OpenCV DIS optical flow (Kroeger et al. 2016).

The within-demonstration default: the paper tracks the object between subsequent frames with the
flow method RAFT (Sec. III-A, "we prefer methods with a high recall over precision"); DIS plays that
role here on the CPU. Every source pixel inside ``mask_a`` gets a correspondence ``p + flow(p)``;
a forward-backward consistency check (the backward flow sampled at the forward target must bring the
point back) removes occluded and mismatched pixels, e.g. where a hand covers the object in image b.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from ditto_core.correspondence._common import check_inputs, check_positive, to_gray
from ditto_core.correspondence._flow import flow_correspondences
from ditto_core.correspondence.base import Correspondences
from ditto_core.errors import InvalidConfig

__all__ = ["DisFlowConfig", "DisFlow"]

DisPreset = Literal["ultrafast", "fast", "medium"]
_PRESETS: dict[str, int] = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclass(frozen=True)
class DisFlowConfig:
    """Options of :class:`DisFlow`."""

    # DIS preset: "medium" is ~3x more accurate than "fast" on textured objects (0.02 px vs 0.06 px on a
    # synthetic shift) and both flows of a 640x480 pair take ~0.08 s on one core; see docs/correspondence.md.
    preset: DisPreset = "medium"
    # Forward-backward consistency threshold in pixels: |p - (q + flow_ba(q))| with q = p + flow_ab(p).
    # 1 px keeps nearly every visible pixel on sharp texture and drops occluded ones (their error is many px).
    fb_threshold: float = 1.0
    # Keep only source pixels on a grid with this step (1 = every masked pixel, the paper's dense RAFT use).
    stride: int = 1
    # Keep at most this many correspondences (seeded random subset after the FB check); None = all.
    max_points: int | None = None
    # Seed of that subset, so results are reproducible.
    seed: int = 0

    def __post_init__(self) -> None:
        if self.preset not in _PRESETS:
            raise InvalidConfig(f"unknown DIS preset {self.preset!r}; valid options are {', '.join(_PRESETS)}")
        check_positive("fb_threshold", self.fb_threshold)
        if int(self.stride) != self.stride or self.stride < 1:
            raise InvalidConfig(f"stride must be an integer >= 1, got {self.stride!r}")
        if self.max_points is not None and (int(self.max_points) != self.max_points or self.max_points < 1):
            raise InvalidConfig(f"max_points must be None or an integer >= 1, got {self.max_points!r}")


class DisFlow:
    """DIS optical flow as a :class:`~ditto_core.correspondence.base.CorrespondenceMethod`.

    Images of different sizes are supported by resizing image b to image a's size for the flow and
    scaling the target coordinates back to image b's pixels.
    """

    name = "dis"

    def __init__(self, config: DisFlowConfig | None = None) -> None:
        self.config = config or DisFlowConfig()

    def _flow(self) -> cv2.DISOpticalFlow:
        # A fresh instance per call: DIS objects keep state and are not safe to share between threads.
        return cv2.DISOpticalFlow.create(_PRESETS[self.config.preset])

    def flow_pair(self, gray_a: np.ndarray, gray_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward (a->b) and backward (b->a) flow, each (H, W, 2) float32 pixels, for same-sized grey images."""
        dis = self._flow()
        forward = dis.calc(gray_a, gray_b, None)  # type: ignore[call-overload]
        backward = dis.calc(gray_b, gray_a, None)  # type: ignore[call-overload]
        return forward, backward

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray) -> Correspondences:
        """Correspondences of the pixels of ``mask_a``.

        Args:
            image_a, image_b: (H, W, 3) uint8 RGB.
            mask_a: (H_a, W_a) bool, the source region.

        Returns:
            Correspondences with ``points_a`` on integer pixels of ``mask_a``, ``points_b`` inside image b and
            ``confidence = exp(-(fb_error / fb_threshold)^2)`` in [exp(-1), 1].
        """
        cfg = self.config
        mask = check_inputs(image_a, image_b, mask_a)
        return flow_correspondences(
            image_a,
            image_b,
            mask,
            self._flow_pair_rgb,
            fb_threshold=cfg.fb_threshold,
            stride=cfg.stride,
            max_points=cfg.max_points,
            seed=cfg.seed,
        )

    def _flow_pair_rgb(self, image_a: np.ndarray, image_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.flow_pair(to_gray(image_a), to_gray(image_b))
