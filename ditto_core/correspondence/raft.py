"""RAFT optical flow (Teed & Deng 2020) as a correspondence method: the paper's within-demonstration choice.

The architecture is :mod:`ditto_core.correspondence.raft_model` (parameter names of torchvision's
``raft_small``/``raft_large``); weights are never downloaded: point ``DITTO_RAFT_WEIGHTS`` or the option
``weights=PATH`` at a torchvision RAFT state dict (e.g. ``raft_small_C_T_V2-01064c6d.pth`` or
``raft_large_C_T_SKHT_V2-ff5fadd5.pth`` from download.pytorch.org). Correspondences are taken from the
flow exactly as for DIS: the pixels of ``mask_a`` that pass a forward-backward check.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ditto_core.correspondence._common import check_inputs, check_positive
from ditto_core.correspondence._flow import flow_correspondences
from ditto_core.correspondence._torch import limit_threads, load_state_dict
from ditto_core.correspondence.base import Correspondences
from ditto_core.errors import InvalidConfig, MissingWeights
from ditto_core.weights import resolve_weight_file

__all__ = ["RAFT_WEIGHTS_ENV", "RaftConfig", "RaftFlow", "load_raft", "resolve_weights"]

RAFT_WEIGHTS_ENV = "DITTO_RAFT_WEIGHTS"
_EXPECTED = (
    "a torchvision RAFT state dict (.pth), e.g. raft_small_C_T_V2-01064c6d.pth or raft_large_C_T_SKHT_V2-ff5fadd5.pth"
)
_HINT = f"set {RAFT_WEIGHTS_ENV}=/path/to/file.pth or pass weights=PATH (get_method('raft', weights=...))"
_LOCK = threading.Lock()


@dataclass(frozen=True)
class RaftConfig:
    """Options of :class:`RaftFlow`."""

    # The weight file; None reads the DITTO_RAFT_WEIGHTS environment variable.
    weights: str | None = None
    # Architecture: "auto" tells small from large by the keys of the state dict.
    variant: Literal["auto", "small", "large"] = "auto"
    # Recurrent refinement steps (torchvision's default 12; the paper's code used RAFT's defaults).
    iterations: int = 12
    # Forward-backward consistency threshold in pixels (see DisFlowConfig).
    fb_threshold: float = 1.0
    # Keep only source pixels on a grid with this step (1 = every masked pixel).
    stride: int = 1
    # Keep at most this many correspondences (seeded random subset); None = all.
    max_points: int | None = None
    seed: int = 0
    # Torch intra-op threads (None: min(4, cpu_count)).
    num_threads: int | None = None

    def __post_init__(self) -> None:
        if self.variant not in ("auto", "small", "large"):
            raise InvalidConfig(f"unknown RAFT variant {self.variant!r}; valid options are auto, small, large")
        if int(self.iterations) != self.iterations or self.iterations < 1:
            raise InvalidConfig(f"iterations must be an integer >= 1, got {self.iterations!r}")
        check_positive("fb_threshold", self.fb_threshold)
        if int(self.stride) != self.stride or self.stride < 1:
            raise InvalidConfig(f"stride must be an integer >= 1, got {self.stride!r}")
        if self.max_points is not None and (int(self.max_points) != self.max_points or self.max_points < 1):
            raise InvalidConfig(f"max_points must be None or an integer >= 1, got {self.max_points!r}")


def resolve_weights(weights: str | None) -> Path:
    """The configured RAFT weight file (option, else ``DITTO_RAFT_WEIGHTS``).

    Raises:
        MissingWeights: none is configured, or the file does not exist.
    """
    return resolve_weight_file(weights, env=RAFT_WEIGHTS_ENV, what="RAFT", hint=f"{_HINT}; expected {_EXPECTED}")


@functools.lru_cache(maxsize=2)
def _load(path: str, mtime: float, variant: str) -> Any:
    from ditto_core.correspondence.raft_model import build_raft

    state = load_state_dict(path, what="RAFT", hint=f"{_HINT}; expected {_EXPECTED}")
    if variant == "auto":
        variant = "large" if any(k.startswith("mask_predictor.") for k in state) else "small"
    model = build_raft("large" if variant == "large" else "small")
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MissingWeights(
            f"RAFT weight file {path!r} does not fit torchvision's raft_{variant} ({first}); expected {_EXPECTED}"
        ) from exc
    return model.eval()


def load_raft(weights: str | None = None, variant: str = "auto") -> Any:
    """The RAFT model for the configured weight file, in eval mode on the CPU, cached per file and variant."""
    file = resolve_weights(weights)
    return _load(str(file.resolve()), file.stat().st_mtime, variant)


class RaftFlow:
    """RAFT as a :class:`~ditto_core.correspondence.base.CorrespondenceMethod` (weights from a local file)."""

    name = "raft"

    def __init__(self, config: RaftConfig | None = None) -> None:
        self.config = config or RaftConfig()

    def flow_pair(self, image_a: np.ndarray, image_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward and backward flow of two same-sized (H, W, 3) uint8 RGB images, each (H, W, 2) float32 pixels."""
        import torch
        import torch.nn.functional as nnf

        model = load_raft(self.config.weights, self.config.variant)
        h, w = image_a.shape[:2]
        pad_h, pad_w = (-h) % 8, (-w) % 8

        def prep(image: np.ndarray) -> torch.Tensor:
            x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float() / 127.5 - 1.0
            return nnf.pad(x, (0, pad_w, 0, pad_h), mode="replicate")

        a, b = prep(image_a), prep(image_b)
        with _LOCK, torch.no_grad():
            flows = model(torch.cat([a, b]), torch.cat([b, a]), self.config.iterations)
        flows = flows[:, :, :h, :w].permute(0, 2, 3, 1).numpy().astype(np.float32)
        return np.ascontiguousarray(flows[0]), np.ascontiguousarray(flows[1])

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray) -> Correspondences:
        """Correspondences of the pixels of ``mask_a`` that pass the forward-backward check.

        Args:
            image_a, image_b: (H, W, 3) uint8 RGB (b is resized to a's size for the flow if they differ).
            mask_a: (H_a, W_a) bool.

        Raises:
            MissingWeights: no RAFT weight file is configured, or it is missing, unreadable or of another model.
        """
        cfg = self.config
        mask = check_inputs(image_a, image_b, mask_a)
        load_raft(cfg.weights, cfg.variant)  # fail early and clearly, even for an empty mask
        limit_threads(cfg.num_threads)
        return flow_correspondences(
            image_a,
            image_b,
            mask,
            self.flow_pair,
            fb_threshold=cfg.fb_threshold,
            stride=cfg.stride,
            max_points=cfg.max_points,
            seed=cfg.seed,
        )
