"""Dense correspondences from OpenCV DIS optical flow (Kroeger et al. 2016).

The within-demonstration default: the paper tracks the object between subsequent frames with the
flow method RAFT (Sec. III-A, "we prefer methods with a high recall over precision"); DIS plays that
role here on the CPU. Every source pixel inside ``mask_a`` gets a correspondence ``p + flow(p)``;
a forward-backward consistency check (the backward flow sampled at the forward target must bring the
point back) removes occluded and mismatched pixels, e.g. where a hand covers the object in image b.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from ditto_core.correspondence._coarse import estimate_object_shift
from ditto_core.correspondence._common import check_inputs, check_positive, to_gray
from ditto_core.correspondence._flow import color_consistent, flow_correspondences, sample_bilinear
from ditto_core.correspondence.base import Correspondences
from ditto_core.errors import InvalidConfig

__all__ = ["DisFlowConfig", "DisFlow"]

_MARGIN = 2.0  # factor by which a shifted candidate must beat the best FB-consistent count so far
_MIN_SHARE = 0.1  # share of mask_a's pixels a shifted candidate must keep to be used at all
# Share of mask_a's pixels (FB- and colour-consistent) a windowed candidate (``coarse_crop``) must keep. Set on
# DITTO-Sim Table I(a): a wrong NCC peak of plug_charger demo 2 (frames 29-33) kept 12 %, the right ones of 9
# recovered pairs 20-59 %.
_CROP_SHARE = 0.15
_ACCEPT = 0.5  # share of mask_a's pixels passing the FB check that accepts a candidate shift at once

DisPreset = Literal["ultrafast", "fast", "medium"]
_PRESETS: dict[str, int] = {
    "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
    "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
    "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
}


@dataclass(frozen=True)
class DisFlowConfig:
    """Options of :class:`DisFlow`."""

    # DIS preset: "medium" is ~3x more accurate than "fast" on textured objects (0.02 px vs 0.06 px on a
    # synthetic shift) and both flows of a 640x480 pair take ~0.08 s on one core; see docs/correspondence.md.
    preset: DisPreset = "medium"
    # Forward-backward consistency threshold in pixels: |p - (q + flow_ba(q))| with q = p + flow_ab(p).
    # 1 px keeps nearly every visible pixel on sharp texture and drops occluded ones (their error is many px).
    fb_threshold: float = 1.0
    # Keep only source pixels on a grid with this step (1 = every masked pixel, the paper's dense RAFT use).
    stride: int = 1
    # Keep at most this many correspondences (seeded random subset after the FB check); None = all.
    max_points: int | None = None
    # Seed of that subset, so results are reproducible.
    seed: int = 0
    # Object-centred coarse initialisation (``_coarse.py``): the translation of mask_a's region (widened by
    # ``coarse_context`` px) found by NCC over image b at ``coarse_scale`` within ``coarse_search`` px; DIS
    # then runs against b moved back by it, so it follows objects that move further than their own size.
    # A shift is tried when the plain flow keeps less than half of mask_a through the FB check, it is at least
    # ``coarse_min_shift`` px and its NCC beats the unshifted template's by ``coarse_min_gain``; the candidate
    # with the most FB-consistent pixels wins, a shifted one only by a factor of 2 (see ``DisFlow.flow_pair``).
    # Drop a correspondence whose colour in b (3x3 blur) is further than this from its colour in a (RGB
    # Euclidean, 0-255 units; None = off): DIS sees grey only, and a hand of similar brightness that covers
    # the object and moves with it passes the forward-backward check.
    color_threshold: float | None = 40.0
    # On the silhouette of mask_a the colour check also compares the unblurred pixels: there the 3x3 blur of a
    # mixes in the occluder (fingers around a half-hidden ball or sponge), so a target that slid onto the
    # hand still passes the blurred test. Only silhouette pixels: inside, texture with sub-pixel flow error
    # fails an unblurred test (raw everywhere cost 10 % of the median inliers on Table I(a)).
    color_edge_raw: bool = True
    # Take correspondences only from source pixels at least this many pixels inside mask_a (0 = all): flow
    # at the silhouette mixes object and background/hand motion and lands just outside the object. Skipped
    # when the eroded mask would keep fewer than ``erode_min_keep`` of the pixels (slivers between fingers).
    erode_px: int = 1
    erode_min_keep: float = 0.5
    coarse_init: bool = True
    coarse_context: int = 7
    coarse_search: int = 240
    coarse_scale: float = 0.5
    coarse_min_shift: float = 16.0
    coarse_min_gain: float = 0.1
    # When neither the plain nor a shifted whole-image flow keeps ``_MIN_SHARE`` of mask_a, the NCC peaks are
    # tried once more on windows: a's bounding box of mask_a widened by ``coarse_crop`` px against b's window
    # moved by the peak, so the object dominates DIS's coarse levels instead of the (moved) static background.
    # None = off.
    coarse_crop: int | None = 16
    # A source region (mask_a) of more pixels than this gets its flow one pyramid level coarser (DIS's finest
    # scale one above the preset's: the medium preset's half resolution becomes a quarter), upsampled bilinearly
    # by DIS: much less flow time on a large object, whose fine alignment the extraction's direct refinement does
    # anyway (ExtractConfig.flow_coarse_above, docs/core.md). None = never.
    coarse_above: int | None = None

    def __post_init__(self) -> None:
        if self.preset not in _PRESETS:
            raise InvalidConfig(f"unknown DIS preset {self.preset!r}; valid options are {', '.join(_PRESETS)}")
        check_positive("fb_threshold", self.fb_threshold)
        if self.color_threshold is not None:
            check_positive("color_threshold", self.color_threshold)
        check_positive("coarse_scale", self.coarse_scale)
        check_positive("coarse_min_shift", self.coarse_min_shift, allow_zero=True)
        check_positive("coarse_min_gain", self.coarse_min_gain, allow_zero=True)
        check_positive("erode_min_keep", self.erode_min_keep, allow_zero=True)
        for name in ("coarse_context", "coarse_search", "erode_px"):
            value = getattr(self, name)
            if int(value) != value or value < 0:
                raise InvalidConfig(f"{name} must be an integer >= 0, got {value!r}")
        if int(self.stride) != self.stride or self.stride < 1:
            raise InvalidConfig(f"stride must be an integer >= 1, got {self.stride!r}")
        if self.coarse_crop is not None and (int(self.coarse_crop) != self.coarse_crop or self.coarse_crop < 0):
            raise InvalidConfig(f"coarse_crop must be None or an integer >= 0, got {self.coarse_crop!r}")
        if self.coarse_above is not None and (int(self.coarse_above) != self.coarse_above or self.coarse_above < 0):
            raise InvalidConfig(f"coarse_above must be None or an integer >= 0 pixels, got {self.coarse_above!r}")
        if self.max_points is not None and (int(self.max_points) != self.max_points or self.max_points < 1):
            raise InvalidConfig(f"max_points must be None or an integer >= 1, got {self.max_points!r}")


class DisFlow:
    """DIS optical flow as a :class:`~ditto_core.correspondence.base.CorrespondenceMethod`.

    Images of different sizes are supported by resizing image b to image a's size for the flow and
    scaling the target coordinates back to image b's pixels.
    """

    name = "dis"

    def __init__(self, config: DisFlowConfig | None = None) -> None:
        self.config = config or DisFlowConfig()

    def _source_pixels(self, mask: np.ndarray) -> np.ndarray:
        """The (H, W) bool source pixels: ``mask`` eroded by ``erode_px`` unless that keeps too few."""
        r = self.config.erode_px
        if r == 0 or not mask.any():
            return mask
        inner = cv2.erode(mask.astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8)).astype(bool)
        return inner if inner.sum() >= self.config.erode_min_keep * mask.sum() else mask

    @staticmethod
    def _edge(mask: np.ndarray) -> np.ndarray:
        """(H, W) bool: the pixels of ``mask`` with a 8-neighbour outside it (its silhouette)."""
        return mask & ~cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)

    def _flow(self, coarse: bool = False) -> cv2.DISOpticalFlow:
        """A DIS instance of the preset (``coarse``: its finest pyramid level one above the preset's)."""
        # A fresh instance per call: DIS objects keep state and are not safe to share between threads.
        dis = cv2.DISOpticalFlow.create(_PRESETS[self.config.preset])
        if coarse:
            dis.setFinestScale(dis.getFinestScale() + 1)
        return dis

    def _coarse(self, mask_a: np.ndarray | None) -> bool:
        """Whether the flow of source region ``mask_a`` is computed one level coarser (``coarse_above``)."""
        limit = self.config.coarse_above
        return limit is not None and mask_a is not None and int(np.count_nonzero(mask_a)) > limit

    def flow_pair(
        self,
        gray_a: np.ndarray,
        gray_b: np.ndarray,
        mask_a: np.ndarray | None = None,
        rgb: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Forward (a->b) and backward (b->a) flow, each (H, W, 2) float32 pixels, for same-sized grey images.

        With ``mask_a`` (H, W) bool and ``coarse_init``, the flows may be computed against b moved back by the
        object's coarse shift (see :class:`DisFlowConfig`); ``self.last_shift`` keeps the shift used (None:
        plain flow). Both returned flows are in a's and b's own coordinates either way. ``rgb``: the (H, W, 3)
        uint8 colour images of a and b, needed by the windowed fallback (``coarse_crop``), which is skipped
        without them.
        """
        cfg = self.config
        self.last_shift: np.ndarray | None = None
        coarse = self._coarse(mask_a)
        if not (cfg.coarse_init and mask_a is not None and mask_a.any()):
            return self._calc(gray_a, gray_b, coarse)
        est = estimate_object_shift(
            gray_a, gray_b, mask_a, context_px=cfg.coarse_context, search_px=cfg.coarse_search,
            scale=cfg.coarse_scale,
        )  # fmt: skip
        # Candidate shifts: none first (so whatever the plain flow already tracks stays as it was), then the NCC
        # peaks, best first, that are a real move and beat the unshifted template. A candidate is accepted once
        # at least ``_ACCEPT`` of mask_a's pixels pass the forward-backward check; otherwise the candidate with
        # the most consistent pixels wins (decided on mask_a and the flows only, never on b's mask).
        candidates: list[np.ndarray | None] = []
        if est is not None:
            for peak, score in ((est.shift, est.score), *est.others):
                moved = float(np.linalg.norm(peak)) >= cfg.coarse_min_shift
                if moved and score - est.zero_score >= cfg.coarse_min_gain:
                    candidates.append(peak)
        candidates.insert(0, None)
        vs, us = np.nonzero(mask_a)
        points = np.stack([us, vs], axis=1).astype(np.float64)
        best: tuple[int, np.ndarray, np.ndarray, np.ndarray | None] | None = None
        for shift in candidates:
            forward, backward = (
                self._calc(gray_a, gray_b, coarse)
                if shift is None
                else self._calc_shifted(gray_a, gray_b, shift, coarse)
            )
            target = points + forward[vs, us]
            fb_error = np.linalg.norm(target + sample_bilinear(backward, target) - points, axis=1)
            consistent = int(np.count_nonzero(fb_error < cfg.fb_threshold))
            # A shifted flow must keep more than ``_MARGIN`` times as many pixels as the best so far: under a
            # large in-plane turn (a mug being tilted) a wrong shift can keep more than a plain flow does; and at
            # least ``_MIN_SHARE`` of mask_a (set after a 32-degree tilt step of pour_cup demo 0, where a wrong
            # shift kept 253 of 5401 pixels and broke that extraction step).
            if best is None or (consistent > _MARGIN * best[0] and consistent >= _MIN_SHARE * len(points)):
                best = (consistent, forward, backward, shift)
            if consistent >= _ACCEPT * len(points):
                break
        assert best is not None
        if cfg.coarse_crop is not None and rgb is not None and len(candidates) > 1:  # windows of the NCC peaks
            best = self._window_fallback(gray_a, gray_b, mask_a, rgb, candidates[1:], points, best)
        self.last_shift = best[3]
        return best[1], best[2]

    def _window_fallback(
        self,
        gray_a: np.ndarray,
        gray_b: np.ndarray,
        mask_a: np.ndarray,
        rgb: tuple[np.ndarray, np.ndarray],
        shifts: list[np.ndarray | None],
        points: np.ndarray,
        best: tuple[int, np.ndarray, np.ndarray, np.ndarray | None],
    ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray | None]:
        """``best`` or a windowed candidate (``_calc_cropped``) that beats it. Tried only when ``best`` keeps less
        than ``_MIN_SHARE`` of mask_a through the FB and the colour check. The windowed flow's FB check alone
        says little (on a window of plain texture DIS finds a self-consistent flow for a wrong shift too), so
        candidates are counted with the colour check; the best needs ``_CROP_SHARE`` of mask_a and more than
        twice both ``best``'s count and the runner-up window's."""
        cfg = self.config
        threshold = cfg.color_threshold if cfg.color_threshold is not None else 40.0
        us, vs = points[:, 0].astype(np.int64), points[:, 1].astype(np.int64)

        def supported(forward: np.ndarray, backward: np.ndarray) -> int:
            target = points + forward[vs, us]
            fb_ok = np.linalg.norm(target + sample_bilinear(backward, target) - points, axis=1) < cfg.fb_threshold
            return int(np.count_nonzero(color_consistent(rgb[0], rgb[1], points, target, fb_ok, threshold)))

        floor = supported(best[1], best[2])
        if floor >= _MIN_SHARE * len(points):
            return best
        tried = []
        for shift in shifts:
            assert shift is not None and cfg.coarse_crop is not None
            forward, backward = self._calc_cropped(gray_a, gray_b, mask_a, shift, cfg.coarse_crop)
            tried.append((supported(forward, backward), forward, backward, shift))
        tried.sort(key=lambda t: -t[0])
        if not tried:
            return best
        count, runner_up = tried[0][0], (tried[1][0] if len(tried) > 1 else 0)
        # A ratio test as Lowe's: the winning window must stand out from the other peaks' windows too.
        if count >= _CROP_SHARE * len(points) and count > _MARGIN * max(floor, runner_up):
            return tried[0]
        return best

    def _calc_cropped(
        self, gray_a: np.ndarray, gray_b: np.ndarray, mask_a: np.ndarray, shift: np.ndarray, margin: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The flow pair of a's window around ``mask_a`` (its bounding box widened by ``margin`` px) and b's
        window moved by the integer-rounded ``shift``, so the object, not the static background, dominates
        DIS's coarse levels. Returned as full-size fields in a's and b's coordinates; outside the windows the
        backward flow is huge, so the forward-backward check rejects everything there."""
        s = np.rint(shift).astype(np.int64)
        h, w = gray_a.shape
        x, y, bw, bh = cv2.boundingRect(mask_a.astype(np.uint8))
        x0, y0, x1, y1 = x - margin, y - margin, x + bw + margin, y + bh + margin

        def cut(g: np.ndarray, dx: int, dy: int) -> np.ndarray:
            M = np.array([[1.0, 0.0, -(x0 + dx)], [0.0, 1.0, -(y0 + dy)]])
            return cv2.warpAffine(g, M, (x1 - x0, y1 - y0), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)

        f, b = self._calc(cut(gray_a, 0, 0), cut(gray_b, int(s[0]), int(s[1])))
        forward = np.zeros((h, w, 2), np.float32)
        backward = np.full((h, w, 2), 1e4, np.float32)
        ax0, ay0, ax1, ay1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        forward[ay0:ay1, ax0:ax1] = f[ay0 - y0 : ay1 - y0, ax0 - x0 : ax1 - x0] + s.astype(np.float32)
        bx0, by0 = max(0, x0 + int(s[0])), max(0, y0 + int(s[1]))
        bx1, by1 = min(w, x1 + int(s[0])), min(h, y1 + int(s[1]))
        if bx1 > bx0 and by1 > by0:
            ox, oy = x0 + int(s[0]), y0 + int(s[1])
            backward[by0:by1, bx0:bx1] = b[by0 - oy : by1 - oy, bx0 - ox : bx1 - ox] - s.astype(np.float32)
        return forward, backward

    def _calc(self, gray_a: np.ndarray, gray_b: np.ndarray, coarse: bool = False) -> tuple[np.ndarray, np.ndarray]:
        dis = self._flow(coarse)
        forward = dis.calc(gray_a, gray_b, None)  # type: ignore[call-overload]
        backward = dis.calc(gray_b, gray_a, None)  # type: ignore[call-overload]
        return forward, backward

    def _calc_shifted(
        self, gray_a: np.ndarray, gray_b: np.ndarray, shift: np.ndarray, coarse: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """The flow pair with image b moved back by the integer-rounded ``shift`` (b'(x) = b(x + s)), so DIS
        sees the object where it is in a and only has a small residual to find; both flows are then put
        back into b's coordinates: forward = f' + s, backward(q) = bw'(q - s) - s."""
        s = np.rint(shift).astype(np.float64)
        h, w = gray_a.shape
        back = np.array([[1.0, 0.0, -s[0]], [0.0, 1.0, -s[1]]])  # dst(x) = src(x + s)
        moved_b = cv2.warpAffine(gray_b, back, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        forward, backward = self._calc(gray_a, moved_b, coarse)
        forward += s.astype(np.float32)
        ahead = np.array([[1.0, 0.0, s[0]], [0.0, 1.0, s[1]]])  # dst(q) = src(q - s)
        backward = cv2.warpAffine(backward, ahead, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
        backward -= s.astype(np.float32)
        return forward, backward

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray) -> Correspondences:
        """Correspondences of the pixels of ``mask_a``.

        Args:
            image_a, image_b: (H, W, 3) uint8 RGB.
            mask_a: (H_a, W_a) bool, the source region.

        Returns:
            Correspondences with ``points_a`` on integer pixels of ``mask_a``, ``points_b`` inside image b and
            ``confidence = exp(-(fb_error / fb_threshold)^2)`` in [exp(-1), 1].
        """
        cfg = self.config
        mask = check_inputs(image_a, image_b, mask_a)
        return flow_correspondences(
            image_a,
            image_b,
            self._source_pixels(mask),
            lambda a, b: self.flow_pair(to_gray(a), to_gray(b), mask, rgb=(a, b)),
            fb_threshold=cfg.fb_threshold,
            stride=cfg.stride,
            max_points=cfg.max_points,
            seed=cfg.seed,
            color_threshold=cfg.color_threshold,
            edge=self._edge(mask) if cfg.color_edge_raw else None,
        )
