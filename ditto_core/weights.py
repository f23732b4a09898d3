"""Local weight files of the optional learned models (RAFT, LoFTR, SAM, Hands23, Contact-GraspNet).

DITTO Studio never downloads weights: a model that needs them is given a file explicitly or through an
environment variable, and every adapter resolves it here, so the errors read the same everywhere.
"""

from __future__ import annotations

import os
from pathlib import Path

from ditto_core.errors import MissingWeights

__all__ = ["resolve_weight_file"]


def resolve_weight_file(weights: str | Path | None, *, env: str, what: str, hint: str) -> Path:
    """The configured weight file of ``what``: ``weights`` if given, else the variable ``env``.

    Args:
        weights: an explicit path (an option or argument), or None to read ``env``.
        env: the environment variable naming the file, e.g. ``"DITTO_RAFT_WEIGHTS"``.
        what: the model, for the messages, e.g. ``"RAFT"``.
        hint: how to configure a file and which one, e.g. ``"set DITTO_RAFT_WEIGHTS=/path/to/file.pth"``.

    Raises:
        MissingWeights: none is configured ("none is configured: <hint>; ... never downloads weights"),
            the path is not a file ("<path>' does not exist"), or it cannot be read.
    """
    raw = str(weights).strip() if weights is not None else os.environ.get(env, "").strip()
    if not raw:
        raise MissingWeights(
            f"{what} needs a local weight file and none is configured: {hint}; DITTO Studio never downloads weights"
        )
    file = Path(raw).expanduser()
    origin = "given" if weights is not None else f"from {env}"
    if not file.is_file():
        raise MissingWeights(f"{what} weight file {str(file)!r} ({origin}) does not exist or is not a file; {hint}")
    if not os.access(file, os.R_OK):
        raise MissingWeights(f"{what} weight file {str(file)!r} ({origin}) is not readable")
    return file
