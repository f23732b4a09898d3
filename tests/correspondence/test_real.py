"""Real image content (tests/data/real_tabletop, a Cheez-It box on a wooden table) warped by a known affine map."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ditto_core.correspondence import get_method
from ditto_core.correspondence._common import in_mask
from ditto_core.correspondence.detect import DetectConfig, detect_box

FRAME = Path(__file__).resolve().parents[1] / "data" / "real_tabletop" / "cheezit" / "rgb" / "00000.png"
pytestmark = pytest.mark.skipif(not FRAME.is_file(), reason="tests/data/real_tabletop is missing")


def real_pair(angle_deg: float, shift: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    image_a = cv2.cvtColor(cv2.imread(str(FRAME)), cv2.COLOR_BGR2RGB)
    h, w = image_a.shape[:2]
    mask_a = np.zeros((h, w), bool)
    mask_a[60:320, 355:505] = True  # the box's visible faces (a rectangle, roughly)
    A = cv2.getRotationMatrix2D((430.0, 190.0), angle_deg, 1.0)
    A[:, 2] += shift
    image_b = cv2.warpAffine(image_a, A, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return image_a, image_b, mask_a, A


def errors(points_a: np.ndarray, points_b: np.ndarray, A: np.ndarray) -> np.ndarray:
    return np.linalg.norm(points_b - (points_a @ A[:, :2].T + A[:, 2]), axis=1)


def test_dis_on_real_texture() -> None:
    image_a, image_b, mask_a, A = real_pair(2.0, (3.3, -2.1))
    c = get_method("dis")(image_a, image_b, mask_a)
    assert in_mask(c.points_a, mask_a).all()
    assert len(c) > 0.7 * mask_a.sum()
    assert np.median(errors(c.points_a, c.points_b, A)) < 0.5


# XFeat's own keypoints jitter by 1-2 px on this frame even for an integer shift (median 1.4 px); refined, they
# do not. Unrefined XFeat is checked with the looser bound.
@pytest.mark.parametrize(
    ("spec", "opts", "bound"), [("sift", {}, 1.5), ("xfeat", {}, 0.5), ("xfeat", {"refine": False}, 3.0)]
)
def test_matchers_on_real_texture_rotated_40_degrees(spec: str, opts: dict[str, object], bound: float) -> None:
    image_a, image_b, mask_a, A = real_pair(40.0, (-60.0, 25.0))
    c = get_method(spec, **opts)(image_a, image_b, mask_a)
    assert in_mask(c.points_a, mask_a).all()
    e = errors(c.points_a, c.points_b, A)
    assert len(c) >= 30 and np.median(e) < bound and np.mean(e < 5) > 0.6


def test_detection_on_real_texture() -> None:
    image_a, image_b, mask_a, A = real_pair(25.0, (-150.0, 60.0))
    detection = detect_box(image_a, image_b, mask_a, DetectConfig(detector="xfeat"))
    assert detection is not None
    corners = np.array([[355, 60], [505, 60], [355, 320], [505, 320]], float) @ A[:, :2].T + A[:, 2]
    x0, y0 = np.maximum(corners.min(axis=0), 0)
    x1, y1 = np.minimum(corners.max(axis=0), [640, 480])
    box = detection.box
    assert box.x0 <= x0 + 2 and box.y0 <= y0 + 2 and box.x1 >= x1 - 2 and box.y1 >= y1 - 2
