"""Resolve a local weight file for an optional model (never downloaded), with clear errors."""

from __future__ import annotations

import os
from pathlib import Path

from ditto_core.errors import MissingWeights

__all__ = ["resolve_weights"]


def resolve_weights(model: str, explicit: str | Path | None, env: str, hint: str) -> Path:
    """The weight file for ``model``: ``explicit`` if given, else the environment variable ``env``.

    Raises:
        MissingWeights: neither is set, or the path is not a readable file; the message names the
            variable and where the weights can be obtained (``hint``).
    """
    raw = str(explicit) if explicit is not None else os.environ.get(env, "").strip()
    if not raw:
        raise MissingWeights(
            f"{model} needs local weights: set {env}=/path/to/weights ({hint}); "
            "DITTO Studio never downloads weights. The default segmentation (mediapipe + tabletop) needs none."
        )
    path = Path(raw).expanduser()
    if not path.is_file():
        raise MissingWeights(f"{model} weights not found: {env} points to {path}, which is not a file")
    if not os.access(path, os.R_OK):
        raise MissingWeights(f"{model} weights at {path} are not readable")
    return path
