"""Hand masks: mediapipe hand landmarks, with a depth/motion/skin fallback (Hands23's role, paper Sec. III-A).

mediapipe 0.10.14 ships its palm-detection and hand-landmark models inside the wheel, so nothing is
downloaded. The mask is the convex hull of the 21 landmarks, dilated by a fraction of the hand's
size, then cut by depth: only pixels within ``depth_band`` of the landmarks' depth stay, which
removes the table and the object behind the fingers. When mediapipe finds no hand (a gloved or
rendered hand, motion blur), the fallback takes what appeared in front of the hand-free first
frame (depth moved closer, or colour changed), minus the tracked object, keeping the regions that
look like skin or enter from the image border (an arm). Each frame reports which source it used.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any

import cv2
import numpy as np

from ditto_core.segment.frame_arrays import depth_squared, depth_valid

__all__ = [
    "HandSource",
    "HandConfig",
    "HandResult",
    "HandDetector",
    "hull_mask",
    "change_mask",
    "skin_mask",
    "warm_up_detector",
    "object_margin",
]


class HandSource(str, Enum):
    """Which cue produced a frame's hand mask."""

    MEDIAPIPE = "mediapipe"
    FALLBACK = "fallback"
    NONE = "none"  # no hand in this frame


@dataclass(frozen=True)
class HandConfig:
    """Options of the hand segmentation."""

    use_mediapipe: bool = True  # False: fallback only (faster; rendered hands)
    max_hands: int = 2
    min_detection_confidence: float = 0.5
    model_complexity: int = 0  # 0 = the light landmark model (CPU speed), 1 = full
    dilate: float = 0.12  # hull dilation, fraction of the hull's diagonal
    depth_band: float = 0.07  # m, keep hull pixels within this depth of the landmarks' median depth
    change_depth: float = 0.012  # m, "moved closer than in frame 0" threshold of the fallback
    change_color: float = 40.0  # RGB distance to frame 0 counted as a change where depth is invalid
    min_area: float = 1.5e-3  # fraction of the image: smaller fallback regions are ignored
    skin_fraction: float = 0.3  # a fallback region this skin-coloured is a hand even off the border
    border_margin: int = 3  # px: a region touching this border band is an arm entering the view
    # a fallback region lying this much inside the previous frame's hand mask, at least this fraction of that
    # mask's size and with min_area skin-coloured px, is still that hand (an arm that ends inside the view once
    # the hand moved in; 0: off)
    follow_fraction: float = 0.5
    object_margin: int = 7  # px dilation of the tracked object removed from the fallback (its moved edge)


@dataclass(frozen=True)
class HandResult:
    """The hand of one frame.

    Attributes:
        mask: (H, W) bool hand pixels (all False when ``source`` is NONE).
        source: which cue produced it.
        landmarks: (M, 21, 2) float64 pixel landmarks (u, v) of the mediapipe hands, (0, 21, 2) if none.
    """

    mask: np.ndarray
    source: HandSource
    landmarks: np.ndarray

    @property
    def present(self) -> bool:
        return self.source is not HandSource.NONE


def hull_mask(landmarks: np.ndarray, shape: tuple[int, int], dilate: float) -> np.ndarray:
    """(H, W) bool convex hull of (21, 2) pixel landmarks, dilated by ``dilate`` x the hull diagonal."""
    m = np.zeros(shape, dtype=np.uint8)
    pts = np.round(np.asarray(landmarks, dtype=np.float64)).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillConvexPoly(m, cv2.convexHull(pts), 1)
    lo, hi = pts.reshape(-1, 2).min(0), pts.reshape(-1, 2).max(0)
    r = max(int(round(dilate * float(np.linalg.norm(hi - lo)))), 1)
    out = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    return np.asarray(out).astype(bool)


def skin_mask(rgb: np.ndarray) -> np.ndarray:
    """(H, W) bool pixels in the usual YCrCb skin range (Cr 135..180, Cb 85..135)."""
    ycc = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2YCrCb)
    cr, cb = ycc[..., 1], ycc[..., 2]
    return (cr >= 135) & (cr <= 180) & (cb >= 85) & (cb <= 135)


def change_mask(
    rgb: np.ndarray, depth: np.ndarray, rgb0: np.ndarray, depth0: np.ndarray, cfg: HandConfig
) -> np.ndarray:
    """(H, W) bool pixels where something appeared in front of the first frame.

    Depth moved closer by more than ``change_depth``; where either depth is invalid, a colour change
    larger than ``change_color`` counts instead.
    """
    v, v0 = depth_valid(depth), depth_valid(depth0)  # frame 0's: once per video (frozen)
    both = v & v0
    with np.errstate(invalid="ignore"):  # where both are valid, depth_squared(depth0) is depth0 ** 2
        closer = both & (depth0 - depth > cfg.change_depth + 0.01 * depth_squared(depth0))
    m = closer
    rest = ~both
    if rest.any():  # colour only where depth cannot tell (cheap: few pixels)
        diff = rgb[rest].astype(np.int32) - rgb0[rest].astype(np.int32)
        m = m.copy()
        m[rest] = (diff * diff).sum(axis=1) > cfg.change_color**2
    m = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    return m.astype(bool)


class HandDetector:
    """Per-frame hand segmentation over one video (keeps mediapipe's tracking state between frames).

    Use one instance per recording, frames in order; call :meth:`close` (or use ``with``) at the end.
    """

    def __init__(self, config: HandConfig | None = None) -> None:
        self.config = config or HandConfig()
        self._mp: Any = None
        if self.config.use_mediapipe:
            try:
                import mediapipe as mp

                self._mp = mp.solutions.hands.Hands(
                    static_image_mode=False,
                    max_num_hands=int(self.config.max_hands),
                    model_complexity=int(self.config.model_complexity),
                    min_detection_confidence=float(self.config.min_detection_confidence),
                    min_tracking_confidence=0.5,
                )
            except ImportError:  # documented: the fallback still works without mediapipe
                self._mp = None

    def __enter__(self) -> HandDetector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._mp is not None:
            self._mp.close()
            self._mp = None

    def landmarks(self, rgb: np.ndarray) -> np.ndarray:
        """(M, 21, 2) float64 pixel landmarks of the hands mediapipe finds in an RGB uint8 image."""
        if self._mp is None:
            return np.zeros((0, 21, 2))
        h, w = rgb.shape[:2]
        res = self._mp.process(np.ascontiguousarray(rgb))
        hands = []
        for lm in res.multi_hand_landmarks or []:
            hands.append([[p.x * w, p.y * h] for p in lm.landmark])
        return np.asarray(hands, dtype=np.float64).reshape(-1, 21, 2)

    def detect(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        *,
        rgb0: np.ndarray | None = None,
        depth0: np.ndarray | None = None,
        object_mask: np.ndarray | None = None,
        previous: np.ndarray | None = None,
    ) -> HandResult:
        """Segment the hand of one frame.

        Args:
            rgb: (H, W, 3) uint8 RGB; depth: (H, W) float metres (NaN invalid).
            rgb0, depth0: the hand-free first frame, for the fallback (omit: no fallback).
            object_mask: (H, W) bool predicted mask of the manipulated object, kept out of the hand.
            previous: (H, W) bool hand mask of the previous frame: a fallback region that mostly lies in it, is of
                its size and holds a hand's worth of skin-coloured pixels (``min_area``) is still the hand, even when
                it neither touches the border nor is mostly skin-coloured (a sleeve).
        """
        cfg = self.config
        shape = depth.shape[:2]
        lms = self.landmarks(rgb)
        obj = np.zeros(shape, dtype=bool) if object_mask is None else np.asarray(object_mask, dtype=bool)
        if lms.shape[0]:
            mask = np.zeros(shape, dtype=bool)
            vd = depth_valid(depth)
            for hand in lms:
                hull = hull_mask(hand, shape, cfg.dilate)
                u = np.clip(np.round(hand[:, 0]).astype(int), 0, shape[1] - 1)
                v = np.clip(np.round(hand[:, 1]).astype(int), 0, shape[0] - 1)
                z = depth[v, u]
                z = z[np.isfinite(z) & (z > 0)]
                if z.size:
                    zc = float(np.median(z))
                    with np.errstate(invalid="ignore"):
                        keep = vd & (np.abs(depth - zc) < cfg.depth_band)
                    hull &= keep | ~vd  # invalid depth inside the hull: keep (fingers often lose depth)
                mask |= hull
            if rgb0 is not None and depth0 is not None:  # the forearm: changed regions attached to the hand
                ch = change_mask(rgb, depth, rgb0, depth0, cfg) & ~object_margin(obj, cfg)
                mask |= _regions_touching(ch, mask)
            return HandResult(mask=mask & ~obj, source=HandSource.MEDIAPIPE, landmarks=lms)
        if rgb0 is None or depth0 is None:
            return HandResult(mask=np.zeros(shape, dtype=bool), source=HandSource.NONE, landmarks=lms)
        ch = change_mask(rgb, depth, rgb0, depth0, cfg) & ~object_margin(obj, cfg)
        mask = self._fallback_regions(ch, rgb, previous)
        src = HandSource.FALLBACK if mask.any() else HandSource.NONE
        return HandResult(mask=mask, source=src, landmarks=lms)

    def _fallback_regions(self, change: np.ndarray, rgb: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
        cfg = self.config
        h, w = change.shape
        n, lab, stats, _ = cv2.connectedComponentsWithStats(change.astype(np.uint8), connectivity=8)
        if n <= 1:
            return np.zeros_like(change)
        skin = skin_mask(rgb)
        min_area = max(int(cfg.min_area * h * w), 30)
        b = int(cfg.border_margin)
        keep = np.zeros(n, dtype=bool)
        for i in range(1, n):
            x, y, ww, hh, area = stats[i]
            if area < min_area:
                continue
            touches = x <= b or y <= b or x + ww >= w - b or y + hh >= h - b
            if touches:
                keep[i] = True
                continue
            region = lab == i
            n_skin = int(skin[region].sum())
            keep[i] = n_skin >= cfg.skin_fraction * area
            if not keep[i] and previous is not None and cfg.follow_fraction > 0 and n_skin >= min_area:
                # still the previous frame's hand: mostly inside its mask, of its size, with a hand's worth of skin
                # in it (a door swung closer than in frame 0 that the hand mask once touched has none)
                inside = float(previous[region].sum())
                keep[i] = inside >= cfg.follow_fraction * area and area >= cfg.follow_fraction * float(previous.sum())
        return keep[lab]


def warm_up_detector(config: HandConfig | None = None, shape: tuple[int, int] = (480, 640)) -> None:
    """Pay the detector's once-per-process start-up now: mediapipe's import (~1 s CPU) and its models' first
    run (a blank ``shape`` frame through a throw-away detector; each :class:`HandDetector` keeps its own
    tracking state, so nothing carries over into the next one)."""
    with HandDetector(config) as det:
        det.landmarks(np.zeros((*shape, 3), dtype=np.uint8))


def object_margin(obj: np.ndarray, cfg: HandConfig) -> np.ndarray:
    """(H, W) bool pixels kept out of the changed regions of the hand: ``obj`` (H, W) bool tracked objects
    dilated by ``cfg.object_margin`` px (a moved object's own edge also came closer than in frame 0)."""
    return _dilate(obj, int(cfg.object_margin))


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    if r <= 0 or not mask.any():
        return mask
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate(mask.astype(np.uint8), k).astype(bool)


def _regions_touching(regions: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """The connected components of ``regions`` that overlap ``seed``."""
    n, lab = cv2.connectedComponents(regions.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros_like(regions)
    hit = np.unique(lab[seed & regions])
    hit = hit[hit > 0]
    return np.isin(lab, hit)
