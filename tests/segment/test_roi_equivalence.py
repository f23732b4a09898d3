"""The box-restricted (ROI) mask tests give the whole-image computations' pixels exactly, at image borders too."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ditto_core.camera import Intrinsics, valid_depth
from ditto_core.segment.propagate import (
    ColorModel,
    PropagateConfig,
    color_veto,
    freeze_depth,
    render_points,
    visible_mask,
)
from ditto_core.segment.track import in_front, on_surface

K = Intrinsics(200.0, 200.0, 80.0, 60.0, 160, 120)


def _render_full(points: np.ndarray, K: Intrinsics, close: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """The whole-image splat render_points replaced (reference)."""
    h, w = K.height, K.width
    zbuf = np.full((h, w), np.inf, dtype=np.float32)
    if points.shape[0] == 0:
        return np.zeros((h, w), dtype=bool), zbuf
    z0 = np.where(points[:, 2] > 0, points[:, 2], np.nan)
    u = np.round(K.fx * points[:, 0] / z0 + K.cx)
    v = np.round(K.fy * points[:, 1] / z0 + K.cy)
    ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    ui, vi, z = u[ok].astype(np.int64), v[ok].astype(np.int64), points[ok, 2].astype(np.float32)
    np.minimum.at(zbuf, (vi, ui), z)
    hit = np.isfinite(zbuf)
    k = np.ones((close, close), np.uint8)
    sil = cv2.morphologyEx(hit.astype(np.uint8), cv2.MORPH_CLOSE, k).astype(bool)
    holes = sil & ~hit
    if holes.any():
        filled = cv2.erode(np.where(hit, zbuf, np.float32(1e6)), k)
        zbuf = np.where(holes, filled, zbuf).astype(np.float32)
        zbuf[zbuf >= 1e6] = np.inf
    return sil, zbuf


def _blob(rng: np.random.Generator, centre: tuple[float, float, float], n: int, spread: float) -> np.ndarray:
    return np.asarray(centre) + spread * rng.standard_normal((n, 3)) * np.array([1.0, 1.0, 0.05])


@pytest.mark.parametrize("case", range(8))
@pytest.mark.parametrize("close", [3, 5, 6])
def test_render_points_equals_whole_image_render(case: int, close: int) -> None:
    rng = np.random.default_rng(case)
    # sparse blobs (holes for the fill) in the middle, across the image's corners and edges, and off-image
    centres = [(0.0, 0.0, 0.8), (-0.32, -0.24, 0.8), (0.33, 0.2, 0.9), (0.0, 0.3, 0.8), (2.0, 0.0, 0.5)]
    P = _blob(rng, centres[case % len(centres)], int(rng.integers(50, 600)), float(rng.uniform(0.01, 0.08)))
    if case == 7:
        P = np.vstack([P, _blob(rng, centres[1], 100, 0.02), [[0.0, 0.0, -1.0]]])
    sil, zb = render_points(P, K, close)
    ref_sil, ref_zb = _render_full(P, K, close)
    assert (sil == ref_sil).all()
    assert np.array_equal(zb, ref_zb)
    assert sil.any() or case == 4


def _scene(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.6, 1.0, (K.height, K.width)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.1] = np.nan
    depth[rng.random(depth.shape) < 0.02] = 0.0
    P = _blob(rng, (float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.2, 0.2)), 0.8), 400, 0.05)
    sil, zb = render_points(P, K)
    zb = np.where(sil, depth + rng.normal(0, 0.01, depth.shape).astype(np.float32), zb).astype(np.float32)
    within = rng.random(depth.shape) < 0.5
    return depth, sil, zb, within


@pytest.mark.parametrize("seed", range(5))
def test_box_restricted_depth_tests_equal_whole_image_tests(seed: int) -> None:
    depth, sil, zb, within = _scene(seed)
    cfg = PropagateConfig()
    sq = np.nan_to_num(depth) ** 2
    vd = valid_depth(depth)
    with np.errstate(invalid="ignore"):
        ref_vis = sil & vd & (np.abs(depth - zb) < cfg.depth_tolerance + 0.02 * sq) & ~within
        ref_on = sil & within & vd & (np.abs(depth - zb) < 0.005 + 0.01 * sq)
        ref_front = sil & within & vd & (depth < zb - 0.006 - 0.01 * sq)
    for d in (depth, freeze_depth(depth.copy())):  # squared per call, and from the frozen image's cache
        assert (visible_mask(sil, zb, d, within, cfg) == ref_vis).all()
        assert (on_surface(sil, zb, d, within, 0.005) == ref_on).all()
        assert (in_front(sil, zb, d, within, 0.006) == ref_front).all()
    empty = np.zeros_like(sil)
    assert not visible_mask(empty, zb, depth, None, cfg).any() and not on_surface(empty, zb, depth, within, 0.1).any()


def test_color_veto_on_the_masks_box_equals_whole_image() -> None:
    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (K.height, K.width, 3), dtype=np.uint8)
    own, other = ColorModel(), ColorModel()
    own.add(rgb, rgb[..., 0] > 128)
    other.add(rgb, rgb[..., 0] <= 128)
    mask = np.zeros((K.height, K.width), dtype=bool)
    mask[30:90, 100:160] = rng.random((60, 60)) < 0.7  # touches the right border
    got = color_veto(rgb, mask, own, other, 1.2)
    idx = ColorModel.index(rgb[mask])
    ref = np.zeros_like(mask)
    ref[mask] = other.likelihood(idx) > 1.2 * own.likelihood(idx)
    assert (got == ref).all() and got.any() and not (got & ~mask).any()
