"""Table plane and segments on real RGB-D frames (6-DOF GraspNet demo data, MIT)."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.camera import lift_depth
from ditto_core.errors import SegmentationFailed
from ditto_core.segment.tabletop import fit_table_plane, plane_heights, segment_tabletop

from .conftest import real_frame


@pytest.mark.parametrize("name", ["mustard", "cheezit"])
def test_single_object_found_with_plausible_size_on_its_depth(name: str) -> None:
    rgb, depth, K = real_frame(name)
    top = segment_tabletop(depth, K)
    assert top.plane.inlier_ratio > 0.6
    # the camera looks down at the table: the normal points back towards it (-z) and up in the image (-y)
    assert top.plane.normal[2] < -0.3 and top.plane.normal[1] < -0.3
    obj = top.segments[0]
    assert 0.05 <= obj.size <= 0.40, obj.extent
    assert obj.area > 5 * (top.segments[1].area if len(top.segments) > 1 else 0)
    # the mask lies on the object's depth: its points form one compact cluster standing on the plane
    pts, _ = lift_depth(depth, K, obj.mask)
    dist = np.linalg.norm(pts - obj.centroid, axis=1)
    assert np.median(dist) < 0.5 * obj.size
    assert np.percentile(top.plane.height(pts), 98) < 0.4
    assert np.percentile(top.plane.height(pts), 50) > 0.02


def test_heights_of_plane_inliers_are_near_zero() -> None:
    _, depth, K = real_frame("mustard")
    plane = fit_table_plane(depth, K)
    h = plane_heights(depth, K, plane)
    table = np.abs(h) < 0.008
    assert table.mean() > 0.4
    # the object's pixels stand well above the table
    top = segment_tabletop(depth, K, plane=plane)
    assert np.nanmedian(h[top.segments[0].mask]) > 0.03


def test_segment_at_finds_nearest_segment() -> None:
    _, depth, K = real_frame("mustard")
    top = segment_tabletop(depth, K)
    seg = top.segments[0]
    ys, xs = np.nonzero(seg.mask)
    assert top.segment_at(xs.mean(), ys.mean()) is seg
    assert top.segment_at(5, 470) is None  # the empty table near the camera


def test_empty_depth_raises() -> None:
    _, depth, K = real_frame("mustard")
    with pytest.raises(SegmentationFailed, match="valid depth pixels"):
        fit_table_plane(np.full_like(depth, np.nan), K)
