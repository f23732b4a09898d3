"""CNOS-like re-detection (paper Sec. III-B, "Detection" column of Table I): find the object in image b,
crop both images to the object, run a correspondence method on the crops, map the matches back.

The paper re-detects with a modified CNOS (DINOv2 descriptors of SAM masks, templates cropped from the
demonstration). Here the object is located with a global matcher (XFeat by default, or SIFT) from
``mask_a`` to the whole of image b, or by normalised cross-correlation template search. The box is
robust to wrong matches: a median/MAD trim of the matched points, the box of the survivors united with
the box of image a's object mapped by a RANSAC 2D similarity fitted to them, then padded. As in the
paper, a wrong box makes the correspondences fail too; ``on_failure`` says what happens when no box is found.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import cv2
import numpy as np

from ditto_core.correspondence._common import check_inputs, to_gray
from ditto_core.correspondence.base import CorrespondenceMethod, Correspondences
from ditto_core.errors import InvalidConfig

__all__ = ["Box", "Detection", "DetectConfig", "DetectedMethod", "detect_box", "mask_box", "match_with_detection"]

Detector = Literal["xfeat", "sift", "template"]
_DETECTORS = ("xfeat", "sift", "template")


class Box(NamedTuple):
    """A pixel box, half-open: columns ``x0 <= u < x1``, rows ``y0 <= v < y1``."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: which (N, 2) (u, v) points lie inside the box."""
        return (
            (points[:, 0] >= self.x0) & (points[:, 0] < self.x1) & (points[:, 1] >= self.y0) & (points[:, 1] < self.y1)
        )


class Detection(NamedTuple):
    """A re-detection: the padded object box in image b and, when one was estimated, the (2, 3) 2D similarity
    mapping image a's pixels to image b's pixels (rotation, scale, shift of the object in the image plane)."""

    box: Box
    similarity: np.ndarray | None


@dataclass(frozen=True)
class DetectConfig:
    """Options of the re-detection step."""

    # How the object is found in image b: a global matcher from mask_a ("xfeat", "sift") or NCC template search.
    detector: Detector = "xfeat"
    # Box padding: this fraction of the box's larger side on every side, plus pad_px.
    padding: float = 0.1
    pad_px: int = 8
    # Median/MAD trim of the matched points in b: keep |p - median| <= mad_k * 1.4826 * MAD per axis.
    mad_k: float = 3.0
    # Fewest surviving matches for a detection; fewer is a failed detection.
    min_matches: int = 6
    # Template search: scales of image a's object crop tried in b.
    template_scales: tuple[float, ...] = (0.8, 1.0, 1.25)
    # Warp image b into image a's object crop with the estimated similarity before running the method, so a
    # local flow method sees the object at the same place, scale and in-plane rotation (False: plain box crops,
    # as the paper's CNOS crops). Matches are mapped back to image b's pixels either way.
    align: bool = True
    # A failed detection: "full" runs the method on the whole image b, "empty" returns no correspondences.
    on_failure: Literal["full", "empty"] = "full"

    def __post_init__(self) -> None:
        if self.detector not in _DETECTORS:
            raise InvalidConfig(f"unknown detector {self.detector!r}; valid options are {', '.join(_DETECTORS)}")
        if self.on_failure not in ("full", "empty"):
            raise InvalidConfig(f"unknown on_failure {self.on_failure!r}; valid options are full, empty")
        if not 0.0 <= self.padding <= 2.0 or self.pad_px < 0:
            raise InvalidConfig(f"padding must be in [0, 2] and pad_px >= 0, got {self.padding!r}, {self.pad_px!r}")
        if self.mad_k <= 0 or self.min_matches < 3:
            raise InvalidConfig(f"mad_k must be > 0 and min_matches >= 3, got {self.mad_k!r}, {self.min_matches!r}")
        if not self.template_scales or min(self.template_scales) <= 0:
            raise InvalidConfig(f"template_scales must be positive, got {self.template_scales!r}")


def mask_box(mask: np.ndarray) -> Box:
    """The tight box of a non-empty (H, W) bool mask."""
    vs, us = np.nonzero(mask)
    return Box(int(us.min()), int(vs.min()), int(us.max()) + 1, int(vs.max()) + 1)


def _pad(box: Box, config: DetectConfig, shape: tuple[int, ...]) -> Box:
    h, w = shape[:2]
    pad = config.padding * max(box.width, box.height) + config.pad_px
    return Box(
        max(0, int(np.floor(box.x0 - pad))),
        max(0, int(np.floor(box.y0 - pad))),
        min(w, int(np.ceil(box.x1 + pad))),
        min(h, int(np.ceil(box.y1 + pad))),
    )


def _box_from_matches(
    c: Correspondences, box_a: Box, config: DetectConfig, shape_b: tuple[int, ...]
) -> Detection | None:
    if len(c) < config.min_matches:
        return None
    pts_b = c.points_b
    median = np.median(pts_b, axis=0)
    mad = np.median(np.abs(pts_b - median), axis=0)
    spread = np.maximum(1.4826 * mad, 2.0)  # a floor of 2 px, so a tight cluster keeps its slightly-off members
    keep = np.all(np.abs(pts_b - median) <= config.mad_k * spread, axis=1)
    if keep.sum() < config.min_matches:
        return None
    kept = c.subset(keep)
    # The matched points may cover only part of the object: also map a's whole object box by a robust similarity.
    sim, inliers = cv2.estimateAffinePartial2D(
        kept.points_a, kept.points_b, method=cv2.RANSAC, ransacReprojThreshold=8.0, maxIters=2000, confidence=0.995
    )
    similarity = None
    points = kept.points_b
    if sim is not None and inliers is not None and int(inliers.sum()) >= config.min_matches:
        scale = float(np.sqrt(abs(np.linalg.det(sim[:, :2]))))
        if 0.25 < scale < 4.0:  # a plausible apparent size change; otherwise trust the trimmed points only
            similarity = sim
            corners = np.array([[box_a.x0, box_a.y0], [box_a.x1, box_a.y0], [box_a.x0, box_a.y1], [box_a.x1, box_a.y1]])
            points = np.concatenate([kept.points_b[inliers.ravel() > 0], corners @ sim[:, :2].T + sim[:, 2]])
    x0, y0 = points.min(axis=0)
    x1, y1 = points.max(axis=0) + 1
    h, w = shape_b[:2]
    box = Box(int(np.floor(max(0, x0))), int(np.floor(max(0, y0))), int(np.ceil(min(w, x1))), int(np.ceil(min(h, y1))))
    if box.width < 2 or box.height < 2:
        return None
    return Detection(_pad(box, config, shape_b), similarity)


def _template_box(image_a: np.ndarray, image_b: np.ndarray, box_a: Box, config: DetectConfig) -> Detection | None:
    template = to_gray(image_a[box_a.y0 : box_a.y1, box_a.x0 : box_a.x1])
    target = to_gray(image_b)
    best: tuple[float, Box, float] | None = None
    for scale in config.template_scales:
        t = cv2.resize(
            template, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        )
        if t.shape[0] < 8 or t.shape[1] < 8 or t.shape[0] > target.shape[0] or t.shape[1] > target.shape[1]:
            continue
        scores = cv2.matchTemplate(target, t, cv2.TM_CCOEFF_NORMED)
        _, score, _, (u, v) = cv2.minMaxLoc(scores)
        if best is None or score > best[0]:
            best = (float(score), Box(u, v, u + t.shape[1], v + t.shape[0]), scale)
    if best is None or best[0] < 0.3:
        return None
    _, found, scale = best
    similarity = np.array([[scale, 0.0, found.x0 - scale * box_a.x0], [0.0, scale, found.y0 - scale * box_a.y0]])
    return Detection(_pad(found, config, image_b.shape), similarity)


def detect_box(
    image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray, config: DetectConfig | None = None
) -> Detection | None:
    """The object's padded box in image b (and the 2D similarity found), or None when it cannot be found.

    Args:
        image_a, image_b: (H, W, 3) uint8 RGB; mask_a: (H_a, W_a) bool, the object in image a.
    """
    from ditto_core.correspondence.registry import get_method

    cfg = config or DetectConfig()
    mask = check_inputs(image_a, image_b, mask_a)
    if not mask.any():
        return None
    box_a = mask_box(mask)
    if cfg.detector == "template":
        return _template_box(image_a, image_b, box_a, cfg)
    matcher = get_method(cfg.detector)
    return _box_from_matches(matcher(image_a, image_b, mask), box_a, cfg, image_b.shape)


def match_with_detection(
    method: CorrespondenceMethod,
    image_a: np.ndarray,
    image_b: np.ndarray,
    mask_a: np.ndarray,
    config: DetectConfig | None = None,
) -> tuple[Correspondences, Box]:
    """Re-detect the object in image b, then run ``method`` on the two object crops.

    Args:
        method: any correspondence method.
        image_a, image_b: (H, W, 3) uint8 RGB; mask_a: (H_a, W_a) bool.

    Returns:
        The correspondences in full-image pixel coordinates (``points_a`` inside ``mask_a``) and the box in
        image b that was used: the detected box, or the whole image b when detection failed and
        ``on_failure="full"`` (with ``on_failure="empty"`` the correspondences are then empty).
    """
    cfg = config or DetectConfig()
    mask = check_inputs(image_a, image_b, mask_a)
    full_b = Box(0, 0, image_b.shape[1], image_b.shape[0])
    if not mask.any():
        return Correspondences.empty(), full_b
    detection = detect_box(image_a, image_b, mask, cfg)
    if detection is None:
        if cfg.on_failure == "empty":
            return Correspondences.empty(), full_b
        detection = Detection(full_b, None)
    box_a = _pad(mask_box(mask), cfg, image_a.shape)
    crop_a = np.ascontiguousarray(image_a[box_a.y0 : box_a.y1, box_a.x0 : box_a.x1])
    crop_mask = np.ascontiguousarray(mask[box_a.y0 : box_a.y1, box_a.x0 : box_a.x1])
    box_b = detection.box
    if cfg.align and detection.similarity is not None:
        # crop-of-a pixels -> image b pixels: the similarity after the crop's offset.
        to_b = detection.similarity.copy()
        to_b[:, 2] += to_b[:, :2] @ [box_a.x0, box_a.y0]
        view_b = cv2.warpAffine(
            image_b, to_b, (box_a.width, box_a.height), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
        )  # fmt: skip
        c = method(crop_a, view_b, crop_mask)
        points_b = c.points_b @ to_b[:, :2].T + to_b[:, 2]
    else:
        view_b = np.ascontiguousarray(image_b[box_b.y0 : box_b.y1, box_b.x0 : box_b.x1])
        c = method(crop_a, view_b, crop_mask)
        points_b = c.points_b + [box_b.x0, box_b.y0]
    h_b, w_b = image_b.shape[:2]
    on_b = (points_b[:, 0] >= 0) & (points_b[:, 0] <= w_b - 1) & (points_b[:, 1] >= 0) & (points_b[:, 1] <= h_b - 1)
    shifted = Correspondences(c.points_a + [box_a.x0, box_a.y0], points_b, c.confidence)
    return shifted.subset(on_b), box_b


class DetectedMethod:
    """A correspondence method preceded by re-detection (spec ``"NAME+detect"``).

    ``last_box`` holds the box in image b of the latest call (for display and evaluation; not thread-safe).
    """

    def __init__(self, method: CorrespondenceMethod, config: DetectConfig | None = None, *, name: str | None = None):
        self.method = method
        self.config = config or DetectConfig()
        self.name = name or f"{method.name}+detect"
        self.last_box: Box | None = None

    def __call__(self, image_a: np.ndarray, image_b: np.ndarray, mask_a: np.ndarray) -> Correspondences:
        c, self.last_box = match_with_detection(self.method, image_a, image_b, mask_a, self.config)
        return c
