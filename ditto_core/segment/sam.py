"""Adapter for Segment Anything (Kirillov et al. 2023), the paper's "segment everything" step.

Used by the appendix heuristic for the secondary object and by point/box prompts when configured.
Weights come from a local file (``DITTO_SAM_WEIGHTS`` or ``SamConfig.weights``), never from the hub;
the model code comes from the ``segment-anything`` package, which is not a default dependency.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ditto_core.errors import InvalidConfig, MissingWeights
from ditto_core.weights import resolve_weight_file

__all__ = ["SAM_ENV", "SamConfig", "SamSegmenter"]

SAM_ENV = "DITTO_SAM_WEIGHTS"
_HINT = "a sam_vit_b_01ec64.pth / sam_vit_l / sam_vit_h checkpoint from the facebookresearch/segment-anything release"


@dataclass(frozen=True)
class SamConfig:
    """Options of the SAM adapter."""

    weights: str | None = None  # path; None: the DITTO_SAM_WEIGHTS environment variable
    model_type: Literal["vit_b", "vit_l", "vit_h"] = "vit_b"  # must match the checkpoint
    points_per_side: int = 32  # automatic mask generator grid

    def __post_init__(self) -> None:
        if self.model_type not in ("vit_b", "vit_l", "vit_h"):
            raise InvalidConfig(f"SAM model_type {self.model_type!r}; valid options are vit_b, vit_l, vit_h")


class SamSegmenter:
    """SAM on the CPU: ``segment_everything(rgb)`` and ``segment_prompt(rgb, points, labels, box)``.

    Raises:
        MissingWeights: no weight file configured/readable, or the ``segment-anything`` package is absent.
    """

    def __init__(self, config: SamConfig | None = None) -> None:
        self.config = config or SamConfig()
        self.weights: Path = resolve_weight_file(
            self.config.weights, env=SAM_ENV, what="SAM", hint=f"set {SAM_ENV}=/path/to/weights ({_HINT})"
        )
        try:
            from segment_anything import sam_model_registry  # type: ignore[import-not-found]
        except ImportError as exc:
            raise MissingWeights(
                f"SAM weights are configured ({self.weights}) but the model code is missing: "
                "pip install segment-anything (it is not a default dependency)"
            ) from exc
        import torch

        model = sam_model_registry[self.config.model_type](checkpoint=None)
        state = torch.load(self.weights, map_location="cpu", weights_only=True)
        model.load_state_dict(state)
        model.eval()
        self._model: Any = model

    def segment_everything(self, rgb: np.ndarray) -> list[np.ndarray]:
        """All SAM masks of an (H, W, 3) uint8 RGB image, (H, W) bool each, largest first."""
        from segment_anything import SamAutomaticMaskGenerator

        gen = SamAutomaticMaskGenerator(self._model, points_per_side=self.config.points_per_side)
        out = gen.generate(np.ascontiguousarray(rgb))
        out.sort(key=lambda m: -int(m["area"]))
        return [np.asarray(m["segmentation"], dtype=bool) for m in out]

    def segment_prompt(
        self,
        rgb: np.ndarray,
        points: np.ndarray | None = None,
        labels: np.ndarray | None = None,
        box: tuple[float, float, float, float] | None = None,
    ) -> np.ndarray:
        """The best SAM mask for (N, 2) pixel points with (N,) labels (1 = object, 0 = background) and/or a box."""
        from segment_anything import SamPredictor

        pred = SamPredictor(self._model)
        pred.set_image(np.ascontiguousarray(rgb))
        masks, scores, _ = pred.predict(
            point_coords=None if points is None else np.asarray(points, dtype=np.float32),
            point_labels=None if labels is None else np.asarray(labels, dtype=np.int32),
            box=None if box is None else np.asarray(box, dtype=np.float32),
            multimask_output=True,
        )
        return np.asarray(masks[int(np.argmax(scores))], dtype=bool)
