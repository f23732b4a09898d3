"""DIS's filters beyond the forward-backward check: coarse object-shift seed, colour check, mask erosion."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ditto_core.correspondence._coarse import estimate_object_shift
from ditto_core.correspondence._common import in_mask, to_gray
from ditto_core.correspondence.dis_flow import DisFlow, DisFlowConfig
from ditto_core.errors import InvalidConfig

from .conftest import make_pair

BIG_SHIFT = (70.0, 24.0)  # further than the object's own diameter (2 x 22 px)


def test_coarse_shift_estimate() -> None:
    pair = make_pair(seed=3, shift=BIG_SHIFT, radius=22.0)
    est = estimate_object_shift(
        to_gray(pair.image_a), to_gray(pair.image_b), pair.mask_a, context_px=7, search_px=240, scale=0.5
    )
    assert est is not None
    assert np.abs(est.shift - BIG_SHIFT).max() <= 2.0
    assert est.score > est.zero_score + 0.1
    assert all(np.abs(o[0] - est.shift).max() > 5 and o[1] <= est.score for o in est.others)  # distinct, worse
    far = estimate_object_shift(
        to_gray(pair.image_a), to_gray(pair.image_b), pair.mask_a, context_px=7, search_px=20, scale=0.5
    )
    assert far is not None and np.abs(far.shift).max() <= 20 + 2  # stays inside the search window


def test_coarse_seed_follows_an_object_moving_further_than_its_size() -> None:
    pair = make_pair(seed=3, shift=BIG_SHIFT, radius=22.0)
    plain = DisFlow(DisFlowConfig(coarse_init=False))(pair.image_a, pair.image_b, pair.mask_a)
    seeded_method = DisFlow()
    seeded = seeded_method(pair.image_a, pair.image_b, pair.mask_a)
    n = int(pair.mask_a.sum())

    def correct(c) -> int:  # type: ignore[no-untyped-def]
        return int((np.linalg.norm(c.points_b - pair.true_b(c.points_a), axis=1) < 1.0).sum())

    assert correct(plain) < 0.2 * n  # from zero, DIS loses the object against the static background
    assert correct(seeded) > 0.75 * n and len(seeded) - correct(seeded) < 0.03 * n
    assert seeded_method.last_shift is not None and np.abs(seeded_method.last_shift - BIG_SHIFT).max() <= 2.0


def test_small_motion_stays_accurate() -> None:
    pair = make_pair()  # 4.3 / -2.7 px: below coarse_min_shift, the plain flow
    method = DisFlow()
    c = method(pair.image_a, pair.image_b, pair.mask_a)
    assert len(c) > 0.9 * pair.mask_a.sum()
    assert np.median(np.linalg.norm(c.points_b - pair.true_b(c.points_a), axis=1)) < 0.5
    assert method.last_shift is None


def _grey_preserving_occluder() -> tuple:  # type: ignore[type-arg]
    """A pair whose b has an occluder over the object's right half with the object's own grey values but
    another hue (the flow, computed on grey, cannot see it); returns (pair, image_b, cover mask in b)."""
    pair = make_pair(seed=5)
    h, w = pair.mask_b.shape
    cover = pair.mask_b & (np.mgrid[0:h, 0:w][1] >= w / 2 + 4.3)
    hue = 120.0 * np.array([0.587, -0.299, 0.0])  # orthogonal to cv2's luminance weights (0.299, 0.587, 0.114)
    image_b = pair.image_b.astype(np.float64)
    image_b[cover] += hue
    image_b = np.clip(image_b, 0, 255).astype(np.uint8)
    return pair, image_b, cover


def test_colour_check_removes_correspondences_onto_an_occluder() -> None:
    pair, image_b, cover = _grey_preserving_occluder()
    grey_diff = np.abs(to_gray(image_b).astype(int) - to_gray(pair.image_b).astype(int))
    assert np.percentile(grey_diff[cover], 90) <= 2  # the occluder is (almost) invisible in grey
    on_cover = lambda c: int(in_mask(c.points_b, cover).sum())  # noqa: E731
    off = DisFlow(DisFlowConfig(color_threshold=None))(pair.image_a, image_b, pair.mask_a)
    on = DisFlow()(pair.image_a, image_b, pair.mask_a)
    visible = lambda c: int((~in_mask(c.points_b, cover)).sum())  # noqa: E731
    assert on_cover(off) > 0.8 * cover.sum()  # the FB check alone keeps them
    assert on_cover(on) < 0.05 * on_cover(off)
    assert visible(on) > 0.95 * visible(off)  # the visible part is kept


def test_erosion_drops_the_silhouette_but_keeps_slivers() -> None:
    pair = make_pair()
    c = DisFlow()(pair.image_a, pair.image_b, pair.mask_a)
    inner = cv2.erode(pair.mask_a.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert in_mask(c.points_a, inner).all() and not in_mask(c.points_a, pair.mask_a & ~inner).any()
    full = DisFlow(DisFlowConfig(erode_px=0))(pair.image_a, pair.image_b, pair.mask_a)
    assert in_mask(full.points_a, pair.mask_a & ~inner).sum() > 100
    sliver = np.zeros_like(pair.mask_a)
    sliver[118:120, 100:220] = True  # 2 px wide: eroding would remove it all
    s = DisFlow()(pair.image_a, pair.image_b, sliver)
    assert len(s) > 0 and in_mask(s.points_a, sliver).all()


def test_filter_config_errors() -> None:
    with pytest.raises(InvalidConfig, match="color_threshold"):
        DisFlowConfig(color_threshold=-1.0)
    with pytest.raises(InvalidConfig, match="erode_px"):
        DisFlowConfig(erode_px=-1)
    with pytest.raises(InvalidConfig, match="coarse_scale"):
        DisFlowConfig(coarse_scale=0.0)
    with pytest.raises(InvalidConfig, match="coarse_search"):
        DisFlowConfig(coarse_search=1.5)  # type: ignore[arg-type]
