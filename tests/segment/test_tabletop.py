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


def test_plane_fit_is_deterministic_and_least_squares_on_the_inliers() -> None:
    from ditto_core.camera import Intrinsics
    from ditto_core.segment.tabletop import ransac_plane

    rng = np.random.default_rng(3)
    # a tilted table z = 1 + 0.2 y (noise 2 mm) with 30 % clutter above it
    xy = rng.uniform(-0.5, 0.5, (4000, 2))
    table = np.column_stack([xy, 1 + 0.2 * xy[:, 1] + rng.normal(0, 0.002, 4000)])
    clutter = np.column_stack([rng.uniform(-0.2, 0.2, (1700, 2)), rng.uniform(0.6, 0.95, 1700)])
    pts = np.vstack([table, clutter])
    n, off, inl = ransac_plane(pts, 0.008, 300, np.random.default_rng(0))
    true = np.array([0.0, 0.2, -1.0]) / np.linalg.norm([0.0, 0.2, -1.0])
    assert abs(abs(float(n @ true)) - 1) < 1e-4
    assert inl[:4000].mean() > 0.99 and inl[4000:].mean() < 0.01
    # the same seed gives the same plane, bit for bit (open3d's parallel RANSAC did not)
    n2, off2, inl2 = ransac_plane(pts, 0.008, 300, np.random.default_rng(0))
    assert (n == n2).all() and off == off2 and (inl == inl2).all()
    # through fit_table_plane on a depth image: identical over repeated calls
    K = Intrinsics(fx=300.0, fy=300.0, cx=40.0, cy=30.0, width=80, height=60)
    v = np.arange(60, dtype=np.float64)[:, None]
    depth = np.repeat(1.0 / (1 - 0.2 * (v - 30) / 300), 80, axis=1).astype(np.float32)
    depth[20:30, 30:50] = 0.8  # a box on it
    from ditto_core.errors import InvalidConfig
    from ditto_core.segment.config import SegmentConfig
    from ditto_core.segment.tabletop import TabletopConfig

    assert SegmentConfig().table.plane_fit == "numpy"  # the segmentation's plane is the deterministic one
    planes = [fit_table_plane(depth, K, SegmentConfig().table) for _ in range(3)]
    assert all((p.normal == planes[0].normal).all() and p.offset == planes[0].offset for p in planes)
    assert planes[0].offset > 0 and planes[0].inlier_ratio > 0.8
    with pytest.raises(InvalidConfig, match="valid options are numpy, open3d"):
        fit_table_plane(depth, K, TabletopConfig(plane_fit="sam"))
