"""Correspondences from a dense flow pair with a forward-backward check (internal, shared by DIS and RAFT)."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from ditto_core.correspondence._common import cap_count, inside
from ditto_core.correspondence.base import Correspondences

# (image_a, image_b) same-sized (H, W, 3) uint8 -> (forward a->b, backward b->a), each (H, W, 2) float32 pixels.
FlowPair = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def flow_correspondences(
    image_a: np.ndarray,
    image_b: np.ndarray,
    mask: np.ndarray,
    flow_pair: FlowPair,
    *,
    fb_threshold: float,
    stride: int,
    max_points: int | None,
    seed: int,
    color_threshold: float | None = None,
    edge: np.ndarray | None = None,
) -> Correspondences:
    """Correspondences of the pixels of ``mask`` (bool, image a's shape) that pass the forward-backward check.

    Image b is resized to image a's size for the flow when their sizes differ, and the targets are mapped
    back to image b's pixels. ``confidence = exp(-(fb_error / fb_threshold)^2)`` in [exp(-1), 1].

    With ``color_threshold`` (RGB units, 0-255), a correspondence whose target colour (bilinear, on a 3x3 box
    blur of both images) differs from its source colour by more than that Euclidean distance is dropped: the
    flows are computed on grey images, and an occluder of similar brightness (a hand over the object) can
    pass the forward-backward check where the occluded part moves with it. Source pixels in ``edge`` (bool,
    image a's shape; the silhouette of the source region) must also pass the test on the unblurred pixels:
    there the blur mixes the occluder into the source colour.
    """
    if stride > 1:
        grid = np.zeros_like(mask)
        grid[::stride, ::stride] = True
        mask = mask & grid
    vs, us = np.nonzero(mask)
    if len(us) == 0:
        return Correspondences.empty()
    h_a, w_a = image_a.shape[:2]
    h_b, w_b = image_b.shape[:2]
    scale = np.array([w_b / w_a, h_b / h_a])
    if (h_a, w_a) != (h_b, w_b):
        image_b = cv2.resize(image_b, (w_a, h_a), interpolation=cv2.INTER_AREA)
    forward, backward = flow_pair(image_a, image_b)

    points_a = np.stack([us, vs], axis=1).astype(np.float64)
    target = points_a + forward[vs, us].astype(np.float64)
    # The backward flow read bilinearly at the (sub-pixel) forward target must lead back to the source pixel.
    back = sample_bilinear(backward, target)
    fb_error = np.linalg.norm(target + back - points_a, axis=1)
    keep = inside(target, (h_a, w_a)) & (fb_error < fb_threshold)
    if color_threshold is not None:
        keep &= color_consistent(image_a, image_b, points_a, target, keep, color_threshold)
        if edge is not None:
            on_edge = edge[vs, us] & keep
            keep &= ~on_edge | color_consistent(image_a, image_b, points_a, target, on_edge, color_threshold, 1)
    points_a, target, fb_error = points_a[keep], target[keep], fb_error[keep]
    subset = cap_count(len(points_a), max_points, seed)
    if subset is not None:
        points_a, target, fb_error = points_a[subset], target[subset], fb_error[subset]
    points_b = (target + 0.5) * scale - 0.5  # pixel centres of the resized b back to b's pixels
    confidence = np.exp(-((fb_error / fb_threshold) ** 2))
    return Correspondences(points_a, points_b, confidence)


def color_consistent(
    image_a: np.ndarray,
    image_b: np.ndarray,
    points_a: np.ndarray,
    target: np.ndarray,
    keep: np.ndarray,
    threshold: float,
    window: int = 3,
) -> np.ndarray:
    """(N,) bool: source and target colours (``window`` x ``window`` box-blurred RGB; 1 = the pixels themselves)
    within ``threshold``; only ``keep`` tested."""
    out = np.zeros(len(points_a), bool)
    if not keep.any():
        return out
    blur_a = (cv2.blur(image_a, (window, window)) if window > 1 else image_a).astype(np.float32)
    blur_b = (cv2.blur(image_b, (window, window)) if window > 1 else image_b).astype(np.float32)
    src = blur_a[points_a[keep, 1].astype(np.int64), points_a[keep, 0].astype(np.int64)]
    dst = sample_bilinear(blur_b, target[keep])
    out[keep] = np.linalg.norm(src - dst, axis=1) <= threshold
    return out


def sample_bilinear(field: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, C) values of the (H, W, C) float32 ``field`` at (N, 2) (u, v) points, bilinear, borders replicated."""
    n = len(points)
    cols = 1024  # cv2.remap needs map sides below 32767, so lay the points out as rows of 1024
    rows = max(1, -(-n // cols))
    flat = np.zeros((rows * cols, 2), np.float32)
    flat[:n] = points
    maps = flat.reshape(rows, cols, 2)
    out = cv2.remap(field, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(rows * cols, -1)[:n]
