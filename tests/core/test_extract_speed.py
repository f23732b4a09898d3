"""The extraction's shortcuts compute the same values as the plain formulations they replace, and skip only
work whose result cannot be used (docs/core.md, "Extraction time")."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.camera import Intrinsics, lift_depth, lift_pixels, mask_bounds, valid_depth
from ditto_core.correspondence import get_method
from ditto_core.correspondence.base import Correspondences
from ditto_core.direct_alignment import _cross, _median
from ditto_core.recording import MaskKind, Recording
from ditto_core.tracking import _centroid, fill_outside, mean_colour
from ditto_core.trajectory import ExtractConfig, extract_trajectory
from tests.core.synth import small_sequence


def _blob(h: int = 60, w: int = 80, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    m = np.zeros((h, w), bool)
    m[12:40, 20:61] = rng.random((28, 41)) > 0.3
    return m


def test_mask_bounds_is_the_nonzero_box() -> None:
    m = _blob()
    vs, us = np.nonzero(m)
    assert mask_bounds(m) == (us.min(), vs.min(), us.max() + 1, vs.max() + 1)
    assert mask_bounds(m.astype(np.uint8) * 7) == mask_bounds(m)
    assert mask_bounds(m[5:50, 10:70]) == (us.min() - 10, vs.min() - 5, us.max() - 9, vs.max() - 4)  # a view
    assert mask_bounds(np.zeros((4, 5), bool)) is None


def test_lift_depth_on_the_mask_box_is_the_whole_image_lift() -> None:
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.4, 1.2, (60, 80)).astype(np.float32)
    depth[rng.random((60, 80)) < 0.2] = np.nan
    K = Intrinsics(90.0, 95.0, 40.0, 30.0, 80, 60)
    m = _blob()
    pts, uv = lift_depth(depth, K, m)
    v, u = np.nonzero(valid_depth(depth) & m)
    np.testing.assert_array_equal(uv, np.stack([u, v], axis=1))
    np.testing.assert_array_equal(pts, lift_pixels(np.stack([u, v], axis=1), depth[v, u], K))
    empty, uv0 = lift_depth(depth, K, np.zeros_like(m))
    assert empty.shape == (0, 3) and uv0.shape == (0, 2)


def test_fill_outside_and_centroid_match_the_whole_image_formulas() -> None:
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)
    m = _blob()
    c = img[m].mean(axis=0).astype(np.uint8)
    np.testing.assert_array_equal(mean_colour(img, m), c)
    ref = img.copy()
    ref[~m] = c
    np.testing.assert_array_equal(fill_outside(img, m), ref)
    # on a crop, with the colour of the whole mask: the crop of the filled image
    np.testing.assert_array_equal(fill_outside(img[5:50, 10:70], m[5:50, 10:70], c), ref[5:50, 10:70])
    np.testing.assert_array_equal(fill_outside(img, np.zeros_like(m)), img)
    vs, us = np.nonzero(m)
    assert _centroid(m) == (us.mean(), vs.mean())


@pytest.mark.parametrize("n", [1, 2, 3, 10, 11, 2000, 2001])
def test_median_and_cross_are_numpys(n: int) -> None:
    rng = np.random.default_rng(n)
    x = rng.normal(size=n)
    assert _median(x) == np.median(x)
    x[0] = np.nan
    assert np.isnan(_median(x)) == np.isnan(np.median(x))
    a, b = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    np.testing.assert_array_equal(_cross(a, b), np.cross(a, b))


def test_mask_cache_decodes_each_mask_once_and_is_read_only() -> None:
    rec = small_sequence(seed=3).recording
    calls: list[tuple[MaskKind, int]] = []

    def load(kind: MaskKind, i: int) -> np.ndarray | None:
        calls.append((kind, i))
        return rec.load_mask(kind, i)

    from dataclasses import replace

    cached = replace(rec, load_mask=load).with_mask_cache(size=2)
    a = cached.mask(MaskKind.OBJECT, 2)
    assert a is not None and cached.mask(MaskKind.OBJECT, 2) is a and len(calls) == 1
    with pytest.raises(ValueError):
        a[0, 0] = True
    cached.mask(MaskKind.HAND, 2)
    cached.mask(MaskKind.OBJECT, 3)  # the cache holds 2: (object, 2) is dropped first
    cached.mask(MaskKind.OBJECT, 2)
    assert calls == [(MaskKind.OBJECT, 2), (MaskKind.HAND, 2), (MaskKind.OBJECT, 3), (MaskKind.OBJECT, 2)]


class _Counting:
    """Wraps a correspondence method and records the number of source pixels of each call."""

    name = "counting"

    def __init__(self) -> None:
        self.inner = get_method("dis")
        self.sources: list[int] = []

    def __call__(self, a: np.ndarray, b: np.ndarray, m: np.ndarray) -> Correspondences:
        self.sources.append(int(m.sum()))
        return self.inner(a, b, m)  # type: ignore[no-any-return]


def test_an_object_too_small_for_a_good_step_goes_to_the_hand_without_object_only_retracking() -> None:
    """With ``min_inliers`` above the object's pixel count every object-only step is weak however it is
    re-tracked: each step costs one object-only flow and the hand-tracked one, not the object-only
    subdivision through the intermediate frames (the result is the hand-tracked step either way)."""
    rec: Recording = small_sequence(seed=3).recording
    obj = [int(m.sum()) for i in range(rec.num_frames) if (m := rec.mask(MaskKind.OBJECT, i)) is not None]
    cfg = ExtractConfig(frames=3, min_inliers=max(obj) + 1, refine=False)
    matcher = _Counting()
    doc = extract_trajectory(rec, cfg, matcher=matcher)
    assert doc.frames == [2, 4, 6]
    assert not any(s.weak for s in doc.steps), "the hand-tracked steps are good (the test's premise)"
    assert len(matcher.sources) == 4  # per step: the object alone, then the object and the hand
    assert any("tracked together with the hand" in w for w in doc.warnings)


def test_depth_at_validity_is_the_row_reduction() -> None:
    """depth_at's four-neighbour test (element-wise max/min) equals the (N, 4) row max/min formula."""
    from ditto_core.tracking import depth_at

    rng = np.random.default_rng(2)
    depth = (0.5 + 0.02 * rng.random((60, 80))).astype(np.float32)
    depth[rng.random(depth.shape) < 0.05] = np.nan
    depth[rng.random(depth.shape) < 0.02] = 0.0
    depth[:20] += 0.3  # a depth step
    uv = rng.random((5000, 2)) * [84, 64] - 2
    z = depth_at(depth, uv)
    u0, v0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    inside = (u0 >= 0) & (u0 < 79) & (v0 >= 0) & (v0 < 59)
    a, b = u0[inside], v0[inside]
    q = np.stack([depth[b, a], depth[b, a + 1], depth[b + 1, a], depth[b + 1, a + 1]], axis=1).astype(np.float64)
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(q), axis=1) & (q.max(axis=1) - q.min(axis=1) < 0.01)
    fu, fv = (uv[:, 0] - u0)[inside], (uv[:, 1] - v0)[inside]
    bil = (q[:, 0] * (1 - fu) + q[:, 1] * fu) * (1 - fv) + (q[:, 2] * (1 - fu) + q[:, 3] * fu) * fv
    assert ok.any() and (~ok).any()
    assert np.array_equal(z[inside][ok], bil[ok])


def test_extraction_gives_dis_the_coarse_flow_limit() -> None:
    from ditto_core.errors import InvalidConfig
    from ditto_core.trajectory import ExtractConfig, extraction_method

    assert extraction_method(ExtractConfig()).config.coarse_above == ExtractConfig().flow_coarse_above  # type: ignore[attr-defined]
    assert extraction_method(ExtractConfig(flow_coarse_above=None)).config.coarse_above is None  # type: ignore[attr-defined]
    own = ExtractConfig(method_options={"coarse_above": 7})  # the method's own option wins
    assert extraction_method(own).config.coarse_above == 7  # type: ignore[attr-defined]
    assert extraction_method(ExtractConfig(method="sift")).name == "sift"
    with pytest.raises(InvalidConfig, match="flow_coarse_above"):
        ExtractConfig(flow_coarse_above=-1)


def test_a_method_other_than_dis_is_built_once(monkeypatch: pytest.MonkeyPatch) -> None:
    import ditto_core.trajectory as trajectory

    built: list[str] = []
    real = trajectory.extraction_method

    def counted(cfg: ExtractConfig):  # type: ignore[no-untyped-def]
        built.append(cfg.method)
        return real(cfg)

    monkeypatch.setattr(trajectory, "extraction_method", counted)
    rec = small_sequence(seed=1).recording
    extract_trajectory(rec, ExtractConfig(frames=3, method="sift", on_failure="identity"))
    assert built == ["sift"]
    built.clear()
    extract_trajectory(rec, ExtractConfig(frames=3))
    assert built == ["dis", "dis"]  # DIS: once with the coarse limit, once without (object + hand regions)


def test_mean_colour_is_numpys_truncated_mean() -> None:
    # random images and masks, a third of them uniform (integer means, where a rounding error would truncate
    # one value lower), and a non-uint8 image (the plain path)
    rng = np.random.default_rng(3)
    for trial in range(200):
        h, w = (int(x) for x in rng.integers(1, 120, 2))
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        if trial % 3 == 0:
            img[:] = rng.integers(0, 256, 3, dtype=np.uint8)
        m = rng.random((h, w)) < rng.random()
        if not m.any():
            assert mean_colour(img, m) is None
            continue
        np.testing.assert_array_equal(mean_colour(img, m), img[m].mean(axis=0).astype(np.uint8))
        f = img.astype(np.float32) / 7
        np.testing.assert_array_equal(mean_colour(f, m), f[m].mean(axis=0))
