"""Adapter for Hands23 (Cheng et al. 2023), the paper's hand / object / secondary-object segmenter.

Hands23 is a detectron2 model; its weights (``model_final.pth``) and config come from local files
(``DITTO_HANDS23_WEIGHTS``, ``DITTO_HANDS23_CONFIG``), never from the hub, and detectron2 plus the
Hands23 code must be installed by the user. Predictions map onto our three mask kinds the way the
DITTO dataset stores them (2 hand, 3 object, 5 secondary/container).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ditto_core.errors import MissingWeights
from ditto_core.recording import MaskKind
from ditto_core.weights import resolve_weight_file

__all__ = ["HANDS23_ENV", "HANDS23_CONFIG_ENV", "Hands23Config", "Hands23Segmenter"]

HANDS23_ENV = "DITTO_HANDS23_WEIGHTS"
HANDS23_CONFIG_ENV = "DITTO_HANDS23_CONFIG"
_HINT = "model_final.pth from the Hands23 release (EgoHOS/hands23_detector)"


@dataclass(frozen=True)
class Hands23Config:
    """Options of the Hands23 adapter."""

    weights: str | None = None  # path; None: DITTO_HANDS23_WEIGHTS
    config_file: str | None = None  # detectron2 yaml; None: DITTO_HANDS23_CONFIG
    score_threshold: float = 0.5


class Hands23Segmenter:
    """``predict(rgb) -> {MaskKind: (H, W) bool}`` with the masks Hands23 finds (kinds it misses are absent).

    Raises:
        MissingWeights: weights/config not configured or readable, or detectron2 is not installed.
    """

    def __init__(self, config: Hands23Config | None = None) -> None:
        self.config = config or Hands23Config()
        self.weights: Path = resolve_weight_file(
            self.config.weights, env=HANDS23_ENV, what="Hands23", hint=f"set {HANDS23_ENV}=/path/to/weights ({_HINT})"
        )
        cfg_file = self.config.config_file or os.environ.get(HANDS23_CONFIG_ENV, "").strip()
        if not cfg_file or not Path(cfg_file).is_file():
            raise MissingWeights(
                f"Hands23 needs its detectron2 config file: set {HANDS23_CONFIG_ENV}=/path/to/config.yaml "
                f"(got {cfg_file or 'nothing'})"
            )
        try:
            from detectron2.config import get_cfg  # type: ignore[import-not-found]
            from detectron2.engine import DefaultPredictor  # type: ignore[import-not-found]
        except ImportError as exc:
            raise MissingWeights(
                f"Hands23 weights are configured ({self.weights}) but detectron2 and the Hands23 code are not "
                "installed (they are not default dependencies)"
            ) from exc
        cfg = get_cfg()
        cfg.merge_from_file(cfg_file)
        cfg.MODEL.WEIGHTS = str(self.weights)
        cfg.MODEL.DEVICE = "cpu"
        cfg.MODEL.ROI_HEADS.SCORE_THRESH_TEST = float(self.config.score_threshold)
        self._predictor: Any = DefaultPredictor(cfg)

    def predict(self, rgb: np.ndarray) -> dict[MaskKind, np.ndarray]:
        """Masks of an (H, W, 3) uint8 RGB image: classes 0 hand, 1 first (manipulated) object, 2 second object."""
        out = self._predictor(np.ascontiguousarray(rgb[..., ::-1]))["instances"].to("cpu")
        masks = out.pred_masks.numpy().astype(bool)
        classes = out.pred_classes.numpy()
        res: dict[MaskKind, np.ndarray] = {}
        for cls, kind in ((0, MaskKind.HAND), (1, MaskKind.OBJECT), (2, MaskKind.SECONDARY)):
            sel = masks[classes == cls]
            if sel.shape[0]:
                res[kind] = sel.any(axis=0)
        return res
