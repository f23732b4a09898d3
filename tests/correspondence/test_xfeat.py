"""XFeat (bundled weights): accuracy on a known warp, 40 degree rotation, mask contract, LighterGlue."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.correspondence import get_method
from ditto_core.correspondence.xfeat import XFeatConfig, rotated_crop, rotation_order
from ditto_core.errors import InvalidConfig

from .conftest import Pair
from .test_dis_sift import check_contract, median_error


def test_xfeat_small_shift(shift_pair: Pair) -> None:
    c = get_method("xfeat")(shift_pair.image_a, shift_pair.image_b, shift_pair.mask_a)
    check_contract(shift_pair, c)
    assert len(c) >= 50
    assert median_error(shift_pair, c) < 0.5  # refined by Lucas-Kanade (XFeat's own keypoints: ~1.2 px)
    raw = get_method("xfeat", refine=False)(shift_pair.image_a, shift_pair.image_b, shift_pair.mask_a)
    assert median_error(shift_pair, raw) < 1.5 and len(raw) >= len(c)


def test_xfeat_handles_40_degree_rotation(rotated_pair: Pair) -> None:
    c = get_method("xfeat")(rotated_pair.image_a, rotated_pair.image_b, rotated_pair.mask_a)
    check_contract(rotated_pair, c)
    assert len(c) >= 50
    assert median_error(rotated_pair, c) < 0.5
    # Without the rotation search, most nearest-neighbour matches are wrong at 40 degrees.
    plain = get_method("xfeat", rotations=1, refine=False)(
        rotated_pair.image_a, rotated_pair.image_b, rotated_pair.mask_a
    )
    assert median_error(rotated_pair, plain) > 3.0


def test_xfeat_lighterglue(shift_pair: Pair, rotated_pair: Pair) -> None:
    method = get_method("xfeat-lighterglue")
    assert method.name == "xfeat-lighterglue"
    for pair, bound in ((shift_pair, 0.5), (rotated_pair, 0.5)):
        c = method(pair.image_a, pair.image_b, pair.mask_a)
        check_contract(pair, c)
        assert len(c) >= 50
        assert median_error(pair, c) < bound


def test_lighterglue_leaves_kornia_lightglue_defaults_alone() -> None:
    from kornia.feature.lightglue import LightGlue

    from ditto_core.correspondence.xfeat import load_xfeat

    load_xfeat(True)
    assert LightGlue.default_conf["descriptor_dim"] == 256 and LightGlue.default_conf["n_layers"] == 9


def test_rotated_crop_maps_back() -> None:
    image = np.zeros((100, 120, 3), np.uint8)
    mask = np.zeros((100, 120), bool)
    mask[30:60, 40:90] = True
    for angle in (0.0, 45.0, -90.0, 180.0):
        view, back = rotated_crop(image, mask, angle, 8)
        assert view.shape[0] % 32 == 0 and view.shape[1] % 32 == 0
        # The crop's centre maps to the view's centre.
        centre_view = np.array([(view.shape[1] - 1) / 2, (view.shape[0] - 1) / 2])
        centre_a = back[:, :2] @ centre_view + back[:, 2]
        assert np.allclose(centre_a, [(32 + 98 - 1) / 2, (22 + 68 - 1) / 2], atol=1e-6)
    assert rotation_order(8)[:3] == [0.0, 45.0, -45.0] and len(set(rotation_order(8))) == 8


def test_xfeat_config_errors() -> None:
    with pytest.raises(InvalidConfig, match="rotations"):
        XFeatConfig(rotations=0)
    with pytest.raises(InvalidConfig, match="top_k"):
        XFeatConfig(top_k=0)
    assert XFeatConfig().num_rotations == 8 and XFeatConfig(rotations=1).num_rotations == 1
