"""DIS flow and SIFT: accuracy on a known warp, mask contract, forward-backward occlusion check."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.correspondence import Correspondences
from ditto_core.correspondence._common import in_mask
from ditto_core.correspondence.dis_flow import DisFlow, DisFlowConfig
from ditto_core.correspondence.sift import SiftConfig, SiftMatcher
from ditto_core.errors import InvalidConfig

from .conftest import Pair, make_pair


def median_error(pair: Pair, c: Correspondences) -> float:
    return float(np.median(np.linalg.norm(c.points_b - pair.true_b(c.points_a), axis=1)))


def check_contract(pair: Pair, c: Correspondences) -> None:
    assert c.points_a.shape == (len(c), 2) and c.points_b.shape == (len(c), 2) and c.confidence.shape == (len(c),)
    assert in_mask(c.points_a, pair.mask_a).all()
    assert ((c.confidence >= 0) & (c.confidence <= 1)).all()


def test_dis_small_shift_is_accurate_and_dense(shift_pair: Pair) -> None:
    c = DisFlow()(shift_pair.image_a, shift_pair.image_b, shift_pair.mask_a)
    check_contract(shift_pair, c)
    assert len(c) > 0.8 * shift_pair.mask_a.sum()
    assert median_error(shift_pair, c) < 0.5


def test_dis_stride_and_max_points(shift_pair: Pair) -> None:
    c = DisFlow(DisFlowConfig(stride=4))(shift_pair.image_a, shift_pair.image_b, shift_pair.mask_a)
    assert (c.points_a % 4 == 0).all() and len(c) > 0.8 * shift_pair.mask_a[::4, ::4].sum()
    c = DisFlow(DisFlowConfig(max_points=500))(shift_pair.image_a, shift_pair.image_b, shift_pair.mask_a)
    assert len(c) == 500
    check_contract(shift_pair, c)


def test_dis_fb_check_removes_occluded_points() -> None:
    pair = make_pair(occlude_right=True)  # a textured 'hand' covers the object's right half in b
    edge = pair.image_a.shape[1] / 2 + 4.3  # the occluder's left edge in b

    def counts(c: Correspondences) -> tuple[int, int]:
        x = pair.true_b(c.points_a)[:, 0]
        return int((x > edge + 3).sum()), int((x < edge - 3).sum())  # (occluded, visible), 3 px margin

    occluded_all, visible_all = counts(
        DisFlow(DisFlowConfig(fb_threshold=1e6, color_threshold=None))(pair.image_a, pair.image_b, pair.mask_a)
    )
    assert occluded_all > 4000 and visible_all > 4000  # without the check, every masked pixel gets a target
    for threshold, max_kept in ((1.0, 0.25), (0.5, 0.1)):
        fb_only = DisFlowConfig(fb_threshold=threshold, color_threshold=None)
        c = DisFlow(fb_only)(pair.image_a, pair.image_b, pair.mask_a)
        occluded, visible = counts(c)
        assert occluded < max_kept * occluded_all, threshold
        assert visible > 0.9 * visible_all, threshold
        x = pair.true_b(c.points_a)[:, 0]
        assert median_error(pair, c.subset(x < edge - 3)) < 0.5


def test_dis_different_image_sizes(shift_pair: Pair) -> None:
    import cv2

    big_b = cv2.resize(shift_pair.image_b, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
    c = DisFlow()(shift_pair.image_a, big_b, shift_pair.mask_a)
    err = np.linalg.norm(c.points_b - ((shift_pair.true_b(c.points_a) + 0.5) * 2 - 0.5), axis=1)
    assert np.median(err) < 1.5


def test_dis_empty_mask(shift_pair: Pair) -> None:
    c = DisFlow()(shift_pair.image_a, shift_pair.image_b, np.zeros_like(shift_pair.mask_a))
    assert len(c) == 0


def test_dis_config_errors() -> None:
    with pytest.raises(InvalidConfig, match="valid options are ultrafast, fast, medium"):
        DisFlowConfig(preset="slow")  # type: ignore[arg-type]
    with pytest.raises(InvalidConfig, match="fb_threshold"):
        DisFlowConfig(fb_threshold=0.0)
    with pytest.raises(InvalidConfig, match="stride"):
        DisFlowConfig(stride=0)


def test_inputs_are_checked(shift_pair: Pair) -> None:
    with pytest.raises(ValueError, match="mask_a must have"):
        DisFlow()(shift_pair.image_a, shift_pair.image_b, shift_pair.mask_a[:10])
    with pytest.raises(ValueError, match="uint8 RGB"):
        DisFlow()(shift_pair.image_a[..., 0], shift_pair.image_b, shift_pair.mask_a)


def test_sift_small_shift(shift_pair: Pair) -> None:
    c = SiftMatcher()(shift_pair.image_a, shift_pair.image_b, shift_pair.mask_a)
    check_contract(shift_pair, c)
    assert len(c) >= 30
    assert median_error(shift_pair, c) < 1.5
    assert np.mean(np.linalg.norm(c.points_b - shift_pair.true_b(c.points_a), axis=1) < 3) > 0.9


def test_sift_handles_40_degree_rotation(rotated_pair: Pair) -> None:
    c = SiftMatcher()(rotated_pair.image_a, rotated_pair.image_b, rotated_pair.mask_a)
    check_contract(rotated_pair, c)
    assert len(c) >= 20
    assert median_error(rotated_pair, c) < 1.5


def test_sift_config_errors() -> None:
    with pytest.raises(InvalidConfig, match="ratio"):
        SiftConfig(ratio=1.5)


def test_sample_bilinear_handles_many_points() -> None:
    from ditto_core.correspondence._flow import sample_bilinear

    rng = np.random.default_rng(0)
    field = rng.uniform(-1, 1, (50, 60, 2)).astype(np.float32)
    pts = np.random.default_rng(1).uniform([0, 0], [59, 49], size=(70_000, 2))
    out = sample_bilinear(field, pts)
    u0, v0 = np.floor(pts).astype(int).T
    fu, fv = (pts - np.floor(pts)).T
    u1, v1 = np.minimum(u0 + 1, 59), np.minimum(v0 + 1, 49)
    expected = (
        field[v0, u0] * ((1 - fu) * (1 - fv))[:, None]
        + field[v0, u1] * (fu * (1 - fv))[:, None]
        + field[v1, u0] * ((1 - fu) * fv)[:, None]
        + field[v1, u1] * (fu * fv)[:, None]
    )
    # OpenCV quantises the interpolation weights to 1/32: an error of at most ~|neighbour difference| / 32.
    assert out.shape == (70_000, 2) and np.abs(out - expected).max() < 2.0 / 32 + 1e-3
