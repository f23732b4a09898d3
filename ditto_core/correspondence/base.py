"""The one interface every correspondence method implements.

``(image_a, image_b, mask_a) -> Correspondences`` with pixel coordinates in both images; lifting to
3D and the rigid fit happen outside (``ditto_core.rigid``), so methods are comparable (paper Table I).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Correspondences", "CorrespondenceMethod"]


@dataclass(frozen=True)
class Correspondences:
    """Matched pixels between two images.

    Attributes:
        points_a: (N, 2) float64 pixel coordinates (u, v) in image a, inside ``mask_a``.
        points_b: (N, 2) float64 pixel coordinates (u, v) in image b.
        confidence: (N,) float64 in [0, 1], higher is better.
    """

    points_a: np.ndarray
    points_b: np.ndarray
    confidence: np.ndarray

    def __len__(self) -> int:
        return int(self.points_a.shape[0])

    @classmethod
    def empty(cls) -> Correspondences:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0,)))

    def subset(self, keep: np.ndarray) -> Correspondences:
        """The correspondences where the (N,) bool or index array ``keep`` selects."""
        return Correspondences(self.points_a[keep], self.points_b[keep], self.confidence[keep])


@runtime_checkable
class CorrespondenceMethod(Protocol):
    """A correspondence method: ``name`` plus a call on two RGB images and a source mask.

    ``image_a``/``image_b``: (H, W, 3) uint8 RGB (sizes may differ); ``mask_a``: (H_a, W_a) bool.
    """

    name: str

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray) -> Correspondences: ...
