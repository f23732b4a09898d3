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


def _hand_with_stripe(hidden: bool) -> tuple:  # type: ignore[type-arg]
    """A textured skin-coloured 'hand' with a 1-px stripe of a ball colour of nearly the same brightness
    (the tennis ball seen between two fingers); in b the hand moves by (3, 2) px and the stripe is either
    visible (moved with it) or ``hidden`` (covered by the hand). Returns (image_a, image_b, stripe mask in a,
    the shift)."""
    rng = np.random.default_rng(7)
    h, w = 240, 320
    from .conftest import texture

    bg = texture(rng, h, w)
    shade = texture(rng, h, w).astype(np.float64).mean(axis=2, keepdims=True) - 128.0
    skin = np.clip(np.array([185.0, 160.0, 148.0]) + 0.3 * shade, 0, 255)
    ball = np.clip(np.array([150.0, 150.0, 80.0]) + 0.3 * shade, 0, 255)
    hand = np.zeros((h, w), bool)
    hand[80:160, 120:200] = True
    stripe = np.zeros((h, w), bool)
    stripe[100:140, 160] = True

    def draw(show_stripe: bool) -> np.ndarray:
        img = np.where(hand[..., None], skin, bg)
        return np.where((stripe & show_stripe)[..., None], ball, img).astype(np.uint8)

    image_a = draw(True)
    shift = (3.0, 2.0)
    M = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
    moved = cv2.warpAffine(draw(not hidden), M, (w, h), flags=cv2.INTER_NEAREST)
    moved_hand = cv2.warpAffine(hand.astype(np.uint8), M, (w, h), flags=cv2.INTER_NEAREST) > 0
    image_b = np.where(moved_hand[..., None], moved, bg).astype(np.uint8)
    return image_a, image_b, stripe, np.array(shift)


def test_silhouette_colour_check_drops_a_sliver_that_the_hand_covers() -> None:
    """A 1-px sliver's 3x3 blur is two thirds hand: the blurred colour check lets its correspondences onto the
    covering hand through; the unblurred test on silhouette pixels removes them and keeps a visible sliver."""
    image_a, hidden_b, stripe, shift = _hand_with_stripe(hidden=True)
    old = DisFlow(DisFlowConfig(color_edge_raw=False))(image_a, hidden_b, stripe)
    new = DisFlow()(image_a, hidden_b, stripe)
    n = int(stripe.sum())
    assert len(old) > 0.5 * n  # FB and blurred colour pass: the hand moves as the ball did
    assert len(new) < 0.1 * n
    _, visible_b, _, _ = _hand_with_stripe(hidden=False)
    kept = DisFlow()(image_a, visible_b, stripe)
    assert len(kept) > 0.8 * n
    assert np.median(np.linalg.norm(kept.points_b - (kept.points_a + shift), axis=1)) < 0.5


def test_window_fallback_only_with_colour_consistent_support() -> None:
    """The windowed flow (coarse_crop) puts a's and b's windows into full-size fields: inside them the flow is
    the shift plus DIS's residual, outside the backward flow is huge (the FB check rejects it); and a pair
    whose shifted candidates fail stays without correspondences rather than taking a wrong window."""
    pair = make_pair(seed=3, shift=BIG_SHIFT, radius=22.0)
    method = DisFlow()
    ga, gb = to_gray(pair.image_a), to_gray(pair.image_b)
    forward, backward = method._calc_cropped(ga, gb, pair.mask_a, np.array(BIG_SHIFT), 16)
    vs, us = np.nonzero(pair.mask_a)
    err = np.linalg.norm(forward[vs, us] - (pair.true_b(np.stack([us, vs], 1)) - np.stack([us, vs], 1)), axis=1)
    assert np.median(err) < 0.5
    assert np.all(np.abs(backward[:10, :10]) > 1e3) and np.all(forward[:10, :10] == 0)
    with pytest.raises(InvalidConfig, match="coarse_crop"):
        DisFlowConfig(coarse_crop=-1)


def test_window_fallback_recovers_when_the_shifted_whole_image_flow_fails(monkeypatch) -> None:
    """On DITTO-Sim the whole-image flow against the shifted b can lose a small carried object to the
    (then moving) background; simulated here by a whole-image shifted flow that matches nothing. The window
    fallback then finds the object; without colour-consistent support (b painted over) it takes nothing."""

    def lost(self, gray_a, gray_b, shift, coarse=False):  # type: ignore[no-untyped-def]
        h, w = gray_a.shape
        return np.zeros((h, w, 2), np.float32), np.full((h, w, 2), 1e4, np.float32)

    monkeypatch.setattr(DisFlow, "_calc_shifted", lost)
    pair = make_pair(seed=3, shift=BIG_SHIFT, radius=22.0)
    n = int(pair.mask_a.sum())
    off = DisFlow(DisFlowConfig(coarse_crop=None))(pair.image_a, pair.image_b, pair.mask_a)
    method = DisFlow()
    on = method(pair.image_a, pair.image_b, pair.mask_a)
    correct = lambda c: int((np.linalg.norm(c.points_b - pair.true_b(c.points_a), axis=1) < 1.0).sum())  # noqa: E731
    assert correct(off) < 0.1 * n
    assert correct(on) > 0.75 * n and len(on) - correct(on) < 0.05 * n
    assert method.last_shift is not None and np.abs(method.last_shift - BIG_SHIFT).max() <= 2.0
    empty_b = np.where(pair.mask_b[..., None], pair.image_a[:1, :1], pair.image_b).astype(np.uint8)
    none = DisFlow()
    assert correct(none(pair.image_a, empty_b, pair.mask_a)) == 0 and none.last_shift is None


def test_large_regions_get_the_flow_one_level_coarser(monkeypatch: pytest.MonkeyPatch) -> None:
    """coarse_above: a source region of more pixels gets DIS's finest scale one above the preset's, a smaller one
    the preset's; the coarser flow of a plain small motion stays within a pixel (the refinement's basin)."""
    pair = make_pair()
    n = int(pair.mask_a.sum())
    scales: list[int] = []
    create = cv2.DISOpticalFlow.create

    def spy(preset: int) -> cv2.DISOpticalFlow:
        dis = create(preset)
        real = dis.calc

        class Wrapped:
            def calc(self, a, b, flow):  # type: ignore[no-untyped-def]
                scales.append(dis.getFinestScale())
                return real(a, b, flow)

            def __getattr__(self, name):  # type: ignore[no-untyped-def]
                return getattr(dis, name)

        return Wrapped()  # type: ignore[return-value]

    monkeypatch.setattr(cv2.DISOpticalFlow, "create", spy)
    fine = DisFlow(DisFlowConfig(coarse_above=n))(pair.image_a, pair.image_b, pair.mask_a)  # n is not above n
    assert set(scales) == {1}  # the medium preset's
    scales.clear()
    coarse = DisFlow(DisFlowConfig(coarse_above=n - 1))(pair.image_a, pair.image_b, pair.mask_a)
    assert set(scales) == {2}
    err = np.linalg.norm(coarse.points_b - pair.true_b(coarse.points_a), axis=1)
    assert len(coarse) > 0.8 * len(fine) and np.median(err) < 1.0
    with pytest.raises(InvalidConfig, match="coarse_above"):
        DisFlowConfig(coarse_above=-5)
