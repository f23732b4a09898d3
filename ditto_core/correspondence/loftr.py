"""LoFTR (Sun et al., CVPR 2021) through kornia: the paper's demonstration->live matcher (Sec. III-B).

``kornia.feature.LoFTR(pretrained=None)`` builds the architecture without downloading anything; the weights
come from a local checkpoint named by ``DITTO_LOFTR_WEIGHTS`` or the option ``weights=PATH`` (kornia's
``loftr_outdoor.ckpt`` / ``loftr_indoor.ckpt``, or the authors' checkpoints, whose ``matcher.`` key prefix is
stripped). Image a is matched on a crop around ``mask_a`` and matches are kept only inside the mask.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ditto_core.correspondence._common import check_inputs, in_mask, to_gray
from ditto_core.correspondence._torch import limit_threads, load_state_dict
from ditto_core.correspondence.base import Correspondences
from ditto_core.errors import InvalidConfig, MissingWeights
from ditto_core.weights import resolve_weight_file

__all__ = ["LOFTR_WEIGHTS_ENV", "LoftrConfig", "LoftrMatcher", "load_loftr", "resolve_weights"]

LOFTR_WEIGHTS_ENV = "DITTO_LOFTR_WEIGHTS"
_EXPECTED = "a LoFTR checkpoint for kornia.feature.LoFTR, e.g. loftr_outdoor.ckpt or loftr_indoor.ckpt"
_HINT = f"set {LOFTR_WEIGHTS_ENV}=/path/to/loftr_outdoor.ckpt or pass weights=PATH (get_method('loftr', weights=...))"
_LOCK = threading.Lock()


@dataclass(frozen=True)
class LoftrConfig:
    """Options of :class:`LoftrMatcher`."""

    # The checkpoint; None reads the DITTO_LOFTR_WEIGHTS environment variable.
    weights: str | None = None
    # True for the "indoor_new" checkpoint (kornia sets the positional-encoding fix for it).
    temp_bug_fix: bool = False
    # Coarse matching-score threshold (LoFTR's default 0.2).
    threshold: float = 0.2
    # Context in pixels kept around mask_a's bounding box when cropping image a.
    crop_margin: int = 32
    # Torch intra-op threads (None: min(4, cpu_count)).
    num_threads: int | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.threshold < 1.0:
            raise InvalidConfig(f"threshold must be in [0, 1), got {self.threshold!r}")
        if int(self.crop_margin) != self.crop_margin or self.crop_margin < 0:
            raise InvalidConfig(f"crop_margin must be an integer >= 0, got {self.crop_margin!r}")


def resolve_weights(weights: str | None) -> Path:
    """The configured LoFTR weight file (option, else ``DITTO_LOFTR_WEIGHTS``).

    Raises:
        MissingWeights: none is configured, or the file does not exist.
    """
    return resolve_weight_file(weights, env=LOFTR_WEIGHTS_ENV, what="LoFTR", hint=f"{_HINT}; expected {_EXPECTED}")


@functools.lru_cache(maxsize=2)
def _load(path: str, mtime: float, temp_bug_fix: bool) -> Any:
    import copy

    from kornia.feature.loftr.loftr import LoFTR, default_cfg

    state = load_state_dict(path, what="LoFTR", hint=f"{_HINT}; expected {_EXPECTED}")
    prefix = "matcher."
    state = {k[len(prefix) :] if k.startswith(prefix) else k: v for k, v in state.items()}
    config: dict[str, Any] = copy.deepcopy(default_cfg)
    config["coarse"]["temp_bug_fix"] = temp_bug_fix
    model = LoFTR(pretrained=None, config=config)
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MissingWeights(
            f"LoFTR weight file {path!r} does not fit kornia's LoFTR ({first}); expected {_EXPECTED}"
        ) from exc
    return model.eval()


def load_loftr(weights: str | None = None, temp_bug_fix: bool = False) -> Any:
    """kornia's LoFTR with the configured checkpoint, in eval mode on the CPU, cached per file."""
    file = resolve_weights(weights)
    return _load(str(file.resolve()), file.stat().st_mtime, temp_bug_fix)


class LoftrMatcher:
    """LoFTR as a :class:`~ditto_core.correspondence.base.CorrespondenceMethod` (weights from a local file)."""

    name = "loftr"

    def __init__(self, config: LoftrConfig | None = None) -> None:
        self.config = config or LoftrConfig()

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray) -> Correspondences:
        """LoFTR matches from a crop around ``mask_a`` to image b, kept where they start inside the mask.

        Args:
            image_a, image_b: (H, W, 3) uint8 RGB (sizes may differ).
            mask_a: (H_a, W_a) bool.

        Returns:
            Correspondences in pixel-centre coordinates; ``confidence`` is LoFTR's coarse matching score.

        Raises:
            MissingWeights: no LoFTR checkpoint is configured, or it is missing, unreadable or of another model.
        """
        import torch

        cfg = self.config
        mask = check_inputs(image_a, image_b, mask_a)
        model = load_loftr(cfg.weights, cfg.temp_bug_fix)
        if not mask.any():
            return Correspondences.empty()
        limit_threads(cfg.num_threads)
        vs, us = np.nonzero(mask)
        h, w = mask.shape
        x0, x1 = max(0, int(us.min()) - cfg.crop_margin), min(w, int(us.max()) + 1 + cfg.crop_margin)
        y0, y1 = max(0, int(vs.min()) - cfg.crop_margin), min(h, int(vs.max()) + 1 + cfg.crop_margin)

        def gray(image: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(to_gray(image)))[None, None].float() / 255.0

        with _LOCK, torch.no_grad():
            model.coarse_matching.thr = cfg.threshold
            out = model({"image0": gray(image_a[y0:y1, x0:x1]), "image1": gray(image_b)})
        # LoFTR puts pixel centres at +0.5 (see kornia's LoFTR docs); ours are at integers.
        points_a = out["keypoints0"].double().numpy().reshape(-1, 2) - 0.5 + [x0, y0]
        points_b = out["keypoints1"].double().numpy().reshape(-1, 2) - 0.5
        confidence = np.clip(out["confidence"].double().numpy().reshape(-1), 0.0, 1.0)
        keep = in_mask(points_a, mask)
        return Correspondences(points_a[keep], points_b[keep], confidence[keep])
