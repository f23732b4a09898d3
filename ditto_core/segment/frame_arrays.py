"""The per-frame arrays the segmentation's per-pixel tests share: frozen depth images, their square and validity
computed once per image, and a mask's box (the tests run on it only).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from ditto_core.camera import mask_bounds, valid_depth

__all__ = ["freeze_depth", "depth_squared", "depth_valid", "box_slices"]

_SQUARED = threading.local()  # per thread and kind, the last few (depth, result) of frozen depth images


def freeze_depth(depth: np.ndarray) -> np.ndarray:
    """``depth`` as a read-only array that owns its data (a copy when it is a view): the images the segmentation
    keeps for a frame, so :func:`depth_squared` may square each once."""
    d = depth if depth.flags.owndata else np.array(depth)
    d.flags.writeable = False
    return d


def _per_frozen(kind: str, depth: np.ndarray, compute: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``compute(depth)`` as a read-only array, computed once per frozen depth image (:func:`freeze_depth`) and kind:
    the results of the last 4 such images are kept per thread, by identity (the reference keeps the image alive;
    frozen, its values cannot change under the cache); any other array is computed on every call."""
    cache: list[tuple[np.ndarray, np.ndarray]] | None = None
    if isinstance(depth, np.ndarray) and depth.flags.owndata and not depth.flags.writeable:
        cache = _SQUARED.__dict__.setdefault(kind, [])
        for d0, out in cache:
            if d0 is depth:
                return out
    out = compute(np.asarray(depth))
    out.flags.writeable = False
    if cache is not None:
        cache.insert(0, (depth, out))
        del cache[4:]
    return out


def depth_squared(depth: np.ndarray) -> np.ndarray:
    """(H, W) depth**2 with 0 where the depth is not finite: the depth-dependent tolerances' term.

    The same values as ``np.nan_to_num(depth) ** 2`` wherever the depth is valid (finite, > 0; every caller
    masks the rest), at a fraction of its cost (no +-inf replacement pass). Read-only; once per frozen depth
    image (:func:`freeze_depth`), so the dozen tests of a frame square it once.
    """
    return _per_frozen("squared", depth, lambda d: np.square(np.where(np.isfinite(d), d, 0)))


def depth_valid(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool :func:`~ditto_core.camera.valid_depth` (finite and > 0), read-only; once per frozen depth image
    (:func:`freeze_depth`), so a frame's tests share it."""
    return _per_frozen("valid", depth, valid_depth)


def box_slices(mask: np.ndarray) -> tuple[slice, slice] | None:
    """The (rows, columns) slices of the tight box of an (H, W) bool mask's pixels, None when it is empty: the
    per-pixel tests of a mask's pixels run on its box only (the same pixels, a fraction of the image)."""
    b = mask_bounds(mask)
    return None if b is None else (slice(b[1], b[3]), slice(b[0], b[2]))
