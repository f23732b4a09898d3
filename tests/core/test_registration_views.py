"""What the tabletop registration computes once per view or per demo (ditto_core.registration_views), and the
ICP's facing-only nearest-neighbour lookup: each equals the computation it replaces."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ditto_core.camera import lift_depth
from ditto_core.recording import MaskKind
from ditto_core.registration import RegistrationConfig, _nearest_facing, prepare_demo_view, prepare_view
from ditto_core.registration_scoring import _hs_hist, _model, _to_plane
from ditto_core.registration_views import clear_demo_views, view_model
from ditto_core.synthetic import LiveScene, SyntheticSequence

from .synth import first_view


def test_nearest_facing_equals_the_full_query_masked() -> None:
    """Looking up only the facing points gives, at every facing point, the full query's distance and index."""
    rng = np.random.default_rng(0)
    tgt = rng.uniform(-0.1, 0.1, (500, 3))
    tree = cKDTree(tgt, leafsize=32)
    qx, qy, qz = (rng.uniform(-0.12, 0.12, (6, 40)) for _ in range(3))
    facing = rng.random((6, 40)) < 0.7
    facing[2] = False  # a hypothesis facing away entirely
    d, idx = _nearest_facing(tree, qx, qy, qz, facing, 0.02)
    d_all, idx_all = tree.query(np.stack([qx, qy, qz], -1).reshape(-1, 3), k=1, distance_upper_bound=0.02)
    d_all, idx_all = d_all.reshape(6, 40), idx_all.reshape(6, 40)
    hit = facing & np.isfinite(d_all)
    assert hit.sum() > 20 and (facing & ~np.isfinite(d_all)).sum() > 0  # both cases occur
    np.testing.assert_array_equal(d[hit], d_all[hit])
    np.testing.assert_array_equal(idx[hit], idx_all[hit])
    assert np.all(np.isinf(d[~hit])) and np.all(idx[~hit] == 0)
    # nothing facing: no query at all, everything unmatched
    d0, i0 = _nearest_facing(tree, qx, qy, qz, np.zeros_like(facing), 0.02)
    assert np.all(np.isinf(d0)) and np.all(i0 == 0)


def test_demo_view_is_prepared_once_per_demo_content(seq: SyntheticSequence) -> None:
    rec = seq.recording
    clear_demo_views()
    a = prepare_demo_view(rec.rgb(0), rec.depth(0), rec.intrinsics)
    b = prepare_demo_view(rec.rgb(0).copy(), rec.depth(0).copy(), rec.intrinsics)  # same content, new arrays
    assert b is a
    ref = prepare_view(rec.rgb(0), rec.depth(0), rec.intrinsics, segments=False)
    np.testing.assert_array_equal(a.lookup, ref.lookup)
    assert a.segments == []
    # another image, or another configuration, is another demo view
    other = rec.rgb(0).copy()
    other[0, 0] += 1
    assert prepare_demo_view(other, rec.depth(0), rec.intrinsics) is not a
    cfg = RegistrationConfig(table_clearance=0.005)
    assert prepare_demo_view(rec.rgb(0), rec.depth(0), rec.intrinsics, config=cfg) is not a
    clear_demo_views()
    assert prepare_demo_view(rec.rgb(0), rec.depth(0), rec.intrinsics) is not a


def test_view_model_is_built_once_and_keeps_the_generator_stream(seq: SyntheticSequence) -> None:
    """A remembered model is the model a fresh build gives, and the generator continues as after a build."""
    rec = seq.recording
    v = first_view(rec, segments=False)
    mask = rec.require_mask(MaskKind.OBJECT, 0)
    cfg = RegistrationConfig()
    fresh_rng = np.random.default_rng(cfg.seed)
    fresh = _model(v, mask, cfg, fresh_rng)
    after_fresh = fresh_rng.random(5)
    r1, r2 = np.random.default_rng(cfg.seed), np.random.default_rng(cfg.seed)
    m1 = view_model(v, mask, cfg, r1)
    m2 = view_model(v, mask, cfg, r2)
    assert m1 is m2 and fresh is not None and m1 is not None
    np.testing.assert_array_equal(m1.cam, fresh.cam)
    np.testing.assert_array_equal(m1.normals, fresh.normals)
    np.testing.assert_array_equal(r1.random(5), after_fresh)
    np.testing.assert_array_equal(r2.random(5), after_fresh)
    # another mask (the secondary object) is another model
    sec = rec.require_mask(MaskKind.SECONDARY, 0)
    assert view_model(v, sec, cfg, np.random.default_rng(cfg.seed)) is not m1


def test_segment_shapes_equal_the_per_segment_computation(live_turned: LiveScene) -> None:
    lv = first_view(live_turned.recording, segments=True)
    want = []
    for s in lv.segments:
        pts, _ = lift_depth(lv.depth, lv.K, s.mask)
        if pts.shape[0] < 20:
            continue
        q = _to_plane(lv, pts)
        c = np.median(q[:, :2], axis=0)
        want.append((_hs_hist(lv.rgb, s.mask), c, np.percentile(q[:, 2], 98),
                     np.percentile(np.linalg.norm(q[:, :2] - c, axis=1), 95)))  # fmt: skip
    got = lv.segment_shapes
    assert len(got) == len(want) >= 2 and lv.segment_shapes is got  # computed once
    for g, (h, c, height, radius) in zip(got, want, strict=True):
        np.testing.assert_array_equal(g.hist, h)
        np.testing.assert_array_equal(g.centre, c)
        assert g.height == height and g.radius == radius


def test_lookup_planes_are_the_lookup_columns(seq: SyntheticSequence) -> None:
    rec = seq.recording
    v = first_view(rec, segments=False)
    planes = v.lookup_planes
    assert all(p.flags.c_contiguous and p.dtype == np.float32 for p in planes) and v.lookup_planes is planes
    for i in range(3):
        np.testing.assert_array_equal(planes[i], v.lookup[:, i])
    # per pixel v * W + u: the view's depth, grey level and high-pass
    np.testing.assert_array_equal(v.lookup, np.stack([v.depth, v.gray, v.highpass], axis=-1).reshape(-1, 3))
