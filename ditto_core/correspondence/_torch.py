"""Torch helpers shared by the learned methods (internal): thread limit, weight loading, image tensors."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from ditto_core.errors import MissingWeights

# Learned matchers run on the CPU in this project (the paper used a GPU; our targets are CPU timings).
DEFAULT_THREADS = max(1, min(4, os.cpu_count() or 1))


def limit_threads(num_threads: int | None) -> None:
    """Cap torch's intra-op threads at ``num_threads`` (None: ``min(4, cpu_count)``), never raising the count."""
    import torch

    wanted = num_threads or DEFAULT_THREADS
    if torch.get_num_threads() > wanted:
        torch.set_num_threads(wanted)


def load_state_dict(path: str | Path, *, what: str, hint: str) -> dict[str, Any]:
    """Load a torch state dict from a local file, safely (``weights_only=True``, never pickled code).

    Args:
        path: the weight file.
        what: the model it is for (in messages), e.g. ``"RAFT (torchvision raft_small/raft_large)"``.
        hint: how to configure another file, e.g. ``"set DITTO_RAFT_WEIGHTS or pass weights=PATH"``.

    Raises:
        MissingWeights: the file does not exist, cannot be read or holds no state dict.
    """
    import torch

    file = Path(path).expanduser()
    if not file.is_file():
        raise MissingWeights(f"{what} weight file {str(file)!r} does not exist; {hint}")
    try:
        state = torch.load(str(file), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types (UnpicklingError, RuntimeError, EOFError, ...)
        raise MissingWeights(
            f"{what} weight file {str(file)!r} is not a readable torch state dict ({exc}); {hint}"
        ) from exc
    # Checkpoints sometimes wrap the state dict ({"state_dict": ...} or {"model": ...}).
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict) or not state or not all(isinstance(k, str) for k in state):
        raise MissingWeights(
            f"{what} weight file {str(file)!r} holds no state dict (found {type(state).__name__}); {hint}"
        )
    return state


def rgb_tensor(image: np.ndarray) -> Any:
    """(H, W, 3) uint8 RGB -> (1, 3, H, W) float32 torch tensor in [0, 1]."""
    import torch

    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float() / 255.0
