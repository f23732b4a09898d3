"""Re-detection: the box holds the object, crops map back, every {method} x {detection} spec is selectable."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.correspondence import all_specs, get_method
from ditto_core.correspondence.detect import DetectConfig, DetectedMethod, detect_box, mask_box, match_with_detection
from ditto_core.correspondence.dis_flow import DisFlow
from ditto_core.errors import InvalidConfig, MissingWeights

from .conftest import Pair, make_pair
from .test_dis_sift import check_contract, median_error


@pytest.fixture(scope="module")
def far_pair() -> Pair:
    """The object moved far (150, 80 px) and turned 30 deg: beyond what a local flow can follow."""
    return make_pair(seed=3, size=(480, 360), radius=50, shift=(110.0, 70.0), angle_deg=30.0)


@pytest.mark.parametrize("detector", ["sift", "xfeat"])
def test_detected_box_contains_the_object(far_pair: Pair, detector: str) -> None:
    detection = detect_box(far_pair.image_a, far_pair.image_b, far_pair.mask_a, DetectConfig(detector=detector))
    assert detection is not None
    box, truth = detection.box, mask_box(far_pair.mask_b)
    assert box.x0 <= truth.x0 and box.y0 <= truth.y0 and box.x1 >= truth.x1 and box.y1 >= truth.y1
    assert box.width * box.height < 4 * truth.width * truth.height  # and is not the whole image


def test_template_detector_finds_a_shifted_object() -> None:
    pair = make_pair(seed=4, size=(480, 360), radius=50, shift=(90.0, -60.0))
    detection = detect_box(pair.image_a, pair.image_b, pair.mask_a, DetectConfig(detector="template"))
    assert detection is not None
    truth = mask_box(pair.mask_b)
    assert detection.box.x0 <= truth.x0 and detection.box.x1 >= truth.x1
    assert detection.box.y0 <= truth.y0 and detection.box.y1 >= truth.y1


def test_dis_with_detection_follows_a_far_rotated_object(far_pair: Pair) -> None:
    plain = DisFlow()(far_pair.image_a, far_pair.image_b, far_pair.mask_a)
    c, box = match_with_detection(DisFlow(), far_pair.image_a, far_pair.image_b, far_pair.mask_a,
                                  DetectConfig(detector="sift"))  # fmt: skip
    check_contract(far_pair, c)
    assert len(c) > 0.8 * far_pair.mask_a.sum()
    assert median_error(far_pair, c) < 0.5
    assert len(plain) == 0 or median_error(far_pair, plain) > 10  # flow alone cannot follow it
    assert box.contains(c.points_b).mean() > 0.99


def test_plain_crops_map_back(far_pair: Pair) -> None:
    c, _ = match_with_detection(get_method("sift"), far_pair.image_a, far_pair.image_b, far_pair.mask_a,
                                DetectConfig(detector="sift", align=False))  # fmt: skip
    check_contract(far_pair, c)
    assert len(c) >= 20 and median_error(far_pair, c) < 1.5


def test_failed_detection(shift_pair: Pair) -> None:
    blank = np.zeros_like(shift_pair.image_b)
    c, box = match_with_detection(DisFlow(), shift_pair.image_a, blank, shift_pair.mask_a,
                                  DetectConfig(detector="sift", on_failure="empty"))  # fmt: skip
    assert len(c) == 0 and tuple(box) == (0, 0, blank.shape[1], blank.shape[0])


def test_detect_specs_and_options(far_pair: Pair) -> None:
    method = get_method("dis+detect", fb_threshold=0.8, detect_detector="sift")
    assert isinstance(method, DetectedMethod) and method.name == "dis+detect"
    assert method.config.detector == "sift" and method.method.config.fb_threshold == 0.8  # type: ignore[attr-defined]
    c = method(far_pair.image_a, far_pair.image_b, far_pair.mask_a)
    assert len(c) > 1000 and method.last_box is not None
    with pytest.raises(InvalidConfig, match="valid options are detect_detector, detect_padding"):
        get_method("dis+detect", detect_detectr="sift")
    with pytest.raises(InvalidConfig, match="valid options are xfeat, sift, template"):
        get_method("sift+detect", detect_detector="cnos")


def test_every_spec_builds(monkeypatch: pytest.MonkeyPatch) -> None:
    """All 14 {method} x {detection} specs construct; weight-file methods then fail clearly without weights."""
    monkeypatch.delenv("DITTO_RAFT_WEIGHTS", raising=False)
    monkeypatch.delenv("DITTO_LOFTR_WEIGHTS", raising=False)
    image = np.zeros((64, 64, 3), np.uint8)
    mask = np.zeros((64, 64), bool)
    mask[20:40, 20:40] = True
    for spec in all_specs():
        method = get_method(spec)
        assert method.name == spec
        if spec.startswith(("raft", "loftr")) and not spec.endswith("+detect"):
            with pytest.raises(MissingWeights):
                method(image, image, mask)
