"""The vectorised pieces of the tabletop registration's scoring (ditto_core.registration_scoring)."""

from __future__ import annotations

import numpy as np

from ditto_core.recording import MaskKind
from ditto_core.registration import RegistrationConfig, _yaw_shift
from ditto_core.registration_scoring import _masked_ncc, _model, _photo_refine
from ditto_core.rigid import transform_points
from ditto_core.synthetic import LiveScene, SyntheticSequence

from .synth import first_view


def test_masked_ncc_matches_the_definition() -> None:
    rng = np.random.default_rng(0)
    n = 400
    a = (200.0 + 3.0 * rng.standard_normal(n)).astype(np.float32)  # bright, weak texture: float32 sums cancel
    b = np.stack([
        0.8 * a + 30.0 + 0.5 * rng.standard_normal(n),  # correlated, other gain and offset
        200.0 + 3.0 * rng.standard_normal(n),  # unrelated
        -a + 400.0,  # anti-correlated
        np.full(n, 120.0),  # constant: no correlation defined
        a.astype(np.float64),  # too few points under the mask
    ]).astype(np.float32)  # fmt: skip
    m = (rng.random(b.shape) < 0.6).astype(np.float32)
    m[4] = 0.0
    m[4, :7] = 1.0
    got = _masked_ncc(a, b, m)
    for i in range(3):
        sel = m[i] > 0
        want = np.corrcoef(a[sel].astype(np.float64), b[i, sel].astype(np.float64))[0, 1]
        assert abs(got[i] - want) < 1e-4, (i, got[i], want)
    assert got[0] > 0.9 and abs(got[1]) < 0.2 and got[2] < -0.999
    assert got[3] == 0.0 and got[4] == 0.0


def test_table_view_lookup_rows(seq: SyntheticSequence) -> None:
    rec = seq.recording
    v = first_view(rec, segments=False)
    h, w = v.depth.shape
    rng = np.random.default_rng(1)
    us, vs = rng.integers(0, w, 50), rng.integers(0, h, 50)
    rows = v.lookup[vs * w + us]
    np.testing.assert_array_equal(rows[:, 0], v.depth[vs, us].astype(np.float32))
    np.testing.assert_array_equal(rows[:, 1], v.gray[vs, us])
    np.testing.assert_array_equal(rows[:, 2], v.highpass[vs, us])


def test_small_model_is_in_random_order(seq: SyntheticSequence) -> None:
    """With fewer points than max_source_points the model keeps them all, shuffled, so that the ICP's prefix
    subset (icp_source_points) covers the whole object, not its top rows."""
    rec = seq.recording
    v = first_view(rec, segments=False)
    mask = rec.require_mask(MaskKind.OBJECT, 0)
    cfg = RegistrationConfig(max_source_points=10**6)
    model = _model(v, mask, cfg, np.random.default_rng(0))
    assert model is not None
    n_all = model.cam.shape[0]
    assert n_all > 2 * RegistrationConfig().icp_source_points
    # the ICP's first icp_source_points points span (almost) the object's full height, as a random subset does
    rows = model.cam[:, 1] / model.cam[:, 2]
    head = rows[: RegistrationConfig().icp_source_points]
    assert np.ptp(head) > 0.8 * np.ptp(rows)
    # and the model is a permutation of the same points (nothing lost)
    full = _model(v, mask, cfg, np.random.default_rng(5))
    assert full is not None
    np.testing.assert_allclose(np.sort(full.cam[:, 0]), np.sort(model.cam[:, 0]))


def test_photo_refine_returns_to_the_true_pose(seq: SyntheticSequence, live_turned: LiveScene) -> None:
    """Three local-search steps from a pose 4-5 mm and 0.03 rad off land on the true demo->live pose."""
    rec = seq.recording
    live = live_turned
    dv = first_view(rec, segments=False)
    lv = first_view(live.recording, segments=False)
    mask = rec.require_mask(MaskKind.OBJECT, 0)
    cfg = RegistrationConfig()
    model = _model(dv, mask, cfg, np.random.default_rng(0))
    assert model is not None
    yaw_t, shift_t = _yaw_shift(dv, lv, live.T_live_demo_object)
    src_c = np.median(model.plane[:, :2], axis=0)
    y, sh = yaw_t + 0.03, shift_t + np.array([0.004, -0.003])
    for step in (cfg.refine_shift, cfg.refine_shift / 2, cfg.refine_shift / 4):
        y, sh = _photo_refine(model, dv, lv, y, sh, src_c, step, cfg)
    # compare where the object's centre lands (the shift alone depends on the rotation centre)
    c, s = np.cos(y), np.sin(y)
    ct, st = np.cos(yaw_t), np.sin(yaw_t)
    at = np.array([[c, -s], [s, c]]) @ src_c + sh
    at_t = np.array([[ct, -st], [st, ct]]) @ src_c + shift_t
    assert abs(y - yaw_t) < 0.01 and np.linalg.norm(at - at_t) < 0.0015, (y - yaw_t, at - at_t)


def test_batched_scores_equal_the_single_scores(seq: SyntheticSequence, live_turned: LiveScene) -> None:
    """_score_batch (all ICP results of a candidate at once) gives _score's numbers for every hypothesis."""
    from ditto_core.registration import _camera_transform
    from ditto_core.registration_scoring import _score, _score_batch

    rec = seq.recording
    live = live_turned
    dv = first_view(rec, segments=False)
    lv = first_view(live.recording, segments=False)
    cfg = RegistrationConfig()
    model = _model(dv, rec.require_mask(MaskKind.OBJECT, 0), cfg, np.random.default_rng(0))
    assert model is not None
    yaw_t, shift_t = _yaw_shift(dv, lv, live.T_live_demo_object)
    rng = np.random.default_rng(2)
    yaws = np.concatenate([[yaw_t], yaw_t + rng.uniform(-3, 3, 7)])
    shifts = np.concatenate([shift_t[None], shift_t + rng.uniform(-0.03, 0.03, (7, 2))])
    Ts = np.stack([_camera_transform(dv, lv, float(y), s) for y, s in zip(yaws, shifts, strict=True)])
    target = transform_points(live.T_live_demo_object, model.cam[:300])  # live points the object should cover
    pairs = (model.cam[:40], transform_points(live.T_live_demo_object, model.cam[:40]))
    batch = _score_batch(model, lv, Ts, yaws, target, pairs, cfg)
    for T, y, b in zip(Ts, yaws, batch, strict=True):
        s = _score(model, dv, lv, T, float(y), target, pairs, cfg)
        for f in ("fitness", "violation", "coverage", "rotation", "yaw"):
            assert abs(getattr(s, f) - getattr(b, f)) < 1e-9, f
        # _score's NCC runs in the images' float32, the batch in float64
        assert abs(s.photometric - b.photometric) < 1e-6 and abs(s.score - b.score) < 1e-6
        assert s.features == b.features and s.box == b.box
        assert np.array_equal(s.inliers, b.inliers) and np.allclose(s.place, b.place, atol=1e-12)
        assert (np.isnan(s.rmse) and np.isnan(b.rmse)) or abs(s.rmse - b.rmse) < 1e-12
    # the true pose scores best, with everything agreeing
    assert int(np.argmax([b.score for b in batch])) == 0 and batch[0].features == 40 and batch[0].coverage > 0.9
