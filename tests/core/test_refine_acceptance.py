"""Acceptance of the direct refinement: a textured cylinder's spin (observable only photometrically), the held-out
agreement check (direct_alignment.photometric_agreement) and its use in extract_trajectory."""

from __future__ import annotations

import numpy as np
import pytest

import ditto_core.extract_refine as extract_refine
import ditto_core.trajectory as trajectory
from ditto_core.camera import Intrinsics, lift_depth
from ditto_core.direct_alignment import DirectRefinement, motion_change, photometric_agreement, refine_motion_direct
from ditto_core.recording import MaskKind
from ditto_core.rigid import rotation_angle
from tests.core.synth import small_sequence

Z0, RADIUS, HALF_LENGTH = 0.45, 0.04, 0.1  # cylinder along the camera's x axis through (0, 0, Z0), metres
K = Intrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)


def _spin(phi: float) -> np.ndarray:
    """(4, 4) turn by ``phi`` rad about the cylinder's own axis (camera frame)."""
    c, s = np.cos(phi), np.sin(phi)
    T = np.eye(4)
    T[1:3, 1:3] = [[c, -s], [s, c]]
    T[1:3, 3] = -T[1:3, 1:3] @ np.array([0.0, Z0]) + np.array([0.0, Z0])
    return T


def _cylinder(phi: float, seed: int, plain_below: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast grey image, depth (1 mm noise) and mask of the cylinder turned by ``phi`` about its axis.

    Its texture depends on the angle about the axis (streaks along it, like the benchmark's paper roll) and its
    shading on the normal under a light fixed in the camera, so the turn leaves the depth unchanged: only the
    texture observes it. With ``plain_below`` the part at camera x < plain_below is plain, unshaded grey:
    nothing in its image or depth observes the turn."""
    vv, uu = np.mgrid[0 : K.height, 0 : K.width].astype(np.float64)
    dx, dy = (uu - K.cx) / K.fx, (vv - K.cy) / K.fy
    a = dy**2 + 1.0
    disc = Z0**2 - a * (Z0**2 - RADIUS**2)
    t = (Z0 - np.sqrt(np.maximum(disc, 0.0))) / a
    mask = (disc > 0) & (np.abs(t * dx) < HALF_LENGTH)
    y, z = t * dy, t
    theta = np.arctan2(y, z - Z0)
    s = theta + phi  # texture coordinate: the turn by phi moves the surface point at s to theta = s - phi
    tex = 0.5 + 0.25 * np.sin(9 * s) + 0.15 * np.sin(23 * s + 0.7) + 0.1 * np.sin(4 * s + 30 * t * dx)
    n = np.stack([np.zeros_like(y), y, z - Z0]) / RADIUS
    light = np.array([0.3, -0.5, -0.81]) / np.linalg.norm([0.3, -0.5, -0.81])
    shade = 0.5 + 0.5 * np.clip(np.einsum("i,ihw->hw", light, n), 0.0, 1.0)
    if plain_below is not None:  # matte and plain: the same grey under any turn
        shade = np.where(t * dx < plain_below, 1.0, shade)
        tex = np.where(t * dx < plain_below, 0.6, tex)
    gray = np.where(mask, 255.0 * tex * shade, 40.0).astype(np.float32)
    rng = np.random.default_rng(seed)
    depth = np.where(mask, z + rng.normal(0.0, 0.001, z.shape), np.nan).astype(np.float32)
    return gray, depth, mask


@pytest.fixture(scope="module")
def cylinder() -> dict[str, object]:
    phi = 0.08
    ga, da, ma = _cylinder(0.0, 1)
    gb, db, mb = _cylinder(phi, 2)
    return {"ga": ga, "da": da, "ma": ma, "gb": gb, "db": db, "mb": mb, "true": _spin(phi)}


def test_the_spin_leaves_the_depth_unchanged(cylinder: dict[str, object]) -> None:
    ok = cylinder["ma"] & cylinder["mb"]  # type: ignore[operator]
    assert np.array_equal(cylinder["ma"], cylinder["mb"])
    assert np.nanmax(np.abs(cylinder["da"][ok] - cylinder["db"][ok])) < 0.01  # type: ignore[index]
    # the image does change: the texture turns with the cylinder
    assert np.mean(np.abs(cylinder["ga"][ok] - cylinder["gb"][ok])) > 10  # type: ignore[index]


def test_refined_spin_is_not_worse_than_the_start(cylinder: dict[str, object]) -> None:
    true = cylinder["true"]
    assert isinstance(true, np.ndarray)
    pts, _ = lift_depth(cylinder["da"], K, cylinder["ma"])  # type: ignore[arg-type]
    c = pts.mean(axis=0)
    for extra in (0.02, -0.03):  # the start turned too far / not far enough about the axis (null space of depth)
        start = _spin(extra) @ true
        r0, _ = motion_change(start, true, c)
        ref = refine_motion_direct(
            cylinder["ga"], cylinder["da"], cylinder["ma"], cylinder["gb"], cylinder["db"], cylinder["mb"],  # type: ignore[arg-type]
            K, start,
        )  # fmt: skip
        r1, t1 = motion_change(ref.T_b_a, true, c)
        # the shading fixed in the camera (it does not turn with the texture) leaves a bias of ~0.005 rad
        assert r1 < 0.4 * r0 and r1 < 0.008 and t1 < 0.001, (extra, r0, r1, t1)


def test_held_out_agreement_prefers_the_true_spin(cylinder: dict[str, object]) -> None:
    true = cylinder["true"]
    assert isinstance(true, np.ndarray)
    cands = [true, _spin(0.03) @ true, _spin(-0.03) @ true, np.eye(4)]
    scores, n = photometric_agreement(
        cylinder["ga"],
        cylinder["da"],
        cylinder["ma"],
        cylinder["gb"],
        cylinder["mb"],
        K,
        cands,  # type: ignore[arg-type]
    )
    assert n > 1000
    assert scores[0] > 0.95 and all(scores[0] > s + 0.05 for s in scores[1:]), scores
    # the pixels the refinement used are held out, and the interior margin excludes the silhouette
    sample = np.argwhere(cylinder["ma"])[:, ::-1][::2]  # type: ignore[call-overload]
    _, n_held = photometric_agreement(
        cylinder["ga"],
        cylinder["da"],
        cylinder["ma"],
        cylinder["gb"],
        cylinder["mb"],
        K,
        cands,
        exclude=sample,  # type: ignore[arg-type]
    )
    assert 0.3 * n < n_held < 0.7 * n
    empty = np.zeros_like(cylinder["ma"])
    nan, zero = photometric_agreement(cylinder["ga"], cylinder["da"], empty, cylinder["gb"], cylinder["mb"], K, [true])  # type: ignore[arg-type]
    assert zero == 0 and np.isnan(nan[0])


def _errors(seq: object, traj: object) -> list[float]:
    P, fr = traj.poses(), traj.frames  # type: ignore[attr-defined]
    T = seq.T_cam_body  # type: ignore[attr-defined]
    return [
        rotation_angle((P[k + 1] @ np.linalg.inv(P[k]))[:3, :3] @ (T[fr[k + 1]] @ np.linalg.inv(T[fr[k]]))[:3, :3].T)
        for k in range(len(fr) - 1)
    ]


def test_a_refinement_the_held_out_pixels_disagree_with_is_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    """A refinement that spins the flow estimate by 0.05 rad (inside the 0.1 rad divergence guard) is dropped:
    the step keeps the flow + RANSAC estimate; without the check it would be accepted."""
    seq = small_sequence(seed=3)
    rec = seq.recording
    calls: list[tuple[np.ndarray, np.ndarray]] = []

    def wrong(gray_a, depth_a, mask_a, gray_b, depth_b, mask_b, K, T_b_a, **kw):  # type: ignore[no-untyped-def]
        pts, _ = lift_depth(depth_a, K, mask_a)
        c = pts.mean(axis=0)
        R = _spin(0.05)[:3, :3]
        D = np.eye(4)
        D[:3, :3], D[:3, 3] = R, c - R @ c
        calls.append((mask_a.copy(), mask_b.copy()))
        return DirectRefinement(D @ T_b_a, int(mask_a.sum()), int(mask_a.sum()), 1, 1.0, 0.0)

    flow = trajectory.extract_trajectory(rec, trajectory.ExtractConfig(frames=5, refine=False))
    monkeypatch.setattr(extract_refine, "refine_motion_direct", wrong)
    checked = trajectory.extract_trajectory(rec, trajectory.ExtractConfig(frames=5, retrack_disputed=0))
    assert calls
    e_flow, e_checked = _errors(seq, flow), _errors(seq, checked)
    assert max(e_checked) <= max(e_flow) + 1e-9 and max(e_checked) < 0.02, (e_flow, e_checked)
    # every rejected object-only refinement was retried with the hand holding it, where both frames have one
    hand = [rec.mask(MaskKind.HAND, f) for f in checked.frames]
    if all(h is not None and h.any() for h in hand):
        assert any(int(a.sum()) > int(calls[0][0].sum()) for a, _ in calls[1:])
    unchecked = trajectory.extract_trajectory(rec, trajectory.ExtractConfig(frames=5, refine_validate=False))
    assert max(_errors(seq, unchecked)) > 0.04  # the test can fail: the wrong refinement would be kept


def test_a_disputed_step_is_re_tracked_two_levels_deep(monkeypatch: pytest.MonkeyPatch) -> None:
    """A step whose every refinement is rejected (here: each moves the flow estimate 0.2 rad, beyond the guard) is
    split at the middle frame, and a half that is disputed again is split once more (the default
    ``retrack_disputed`` = 2), down to consecutive frames; with one level it stops at the middle frame."""
    seq = small_sequence(seed=3)
    rec = seq.recording

    def diverged(gray_a, depth_a, mask_a, gray_b, depth_b, mask_b, K, T_b_a, **kw):  # type: ignore[no-untyped-def]
        pts, _ = lift_depth(depth_a, K, mask_a)
        c = pts.mean(axis=0)
        D = np.eye(4)
        D[:3, :3] = _spin(0.2)[:3, :3]
        D[:3, 3] = c - D[:3, :3] @ c
        return DirectRefinement(D @ T_b_a, int(mask_a.sum()), int(mask_a.sum()), 1, 1.0, 0.0)

    monkeypatch.setattr(extract_refine, "refine_motion_direct", diverged)
    deep = trajectory.extract_trajectory(rec, trajectory.ExtractConfig(frames=2))
    shallow = trajectory.extract_trajectory(rec, trajectory.ExtractConfig(frames=2, retrack_disputed=1))
    assert deep.frames == [2, 6] and shallow.frames == [2, 6]
    assert shallow.steps[0].via == [4]
    assert deep.steps[0].via == [3, 4, 5]
    assert not deep.steps[0].weak
    # the chained flow estimates through the consecutive frames still give the motion (the refinement is dropped)
    assert max(_errors(seq, deep)) < 0.02


def test_a_support_region_fixes_what_the_object_leaves_unobserved() -> None:
    """A plain (untextured) part of the cylinder is the object, its textured end a rigidly attached support (the
    hand holding it): the object's pixels cannot see the spin, so its refinement keeps a start that is 0.03 rad
    off; with the support's pixels at a weight of 0.1 the refinement recovers the spin."""
    phi, split = 0.08, 0.05
    ga, da, full_a = _cylinder(0.0, 1, plain_below=split)
    gb, db, full_b = _cylinder(phi, 2, plain_below=split)
    rng = np.random.default_rng(5)  # camera noise, 2 grey levels
    ga, gb = ga + rng.normal(0, 2, ga.shape).astype(np.float32), gb + rng.normal(0, 2, gb.shape).astype(np.float32)
    x = (np.arange(K.width) - K.cx) / K.fx * Z0  # camera x at the cylinder's depth, per column
    plain = (x < split - 0.01)[None, :]
    obj_a, obj_b = full_a & plain, full_b & plain
    sup_a, sup_b = full_a & ~plain, full_b & ~plain
    true = _spin(phi)
    start = _spin(0.03) @ true
    pts, _ = lift_depth(da, K, obj_a)
    c = pts.mean(axis=0)
    alone = refine_motion_direct(ga, da, obj_a, gb, db, obj_b, K, start)
    held = refine_motion_direct(ga, da, obj_a, gb, db, obj_b, K, start, support_a=sup_a, support_b=sup_b,
                                support_weight=0.1)  # fmt: skip
    r_alone, _ = motion_change(alone.T_b_a, true, c)
    r_held, t_held = motion_change(held.T_b_a, true, c)
    assert r_alone > 0.02, r_alone  # unobserved: the object alone keeps the start's error
    assert r_held < 0.006 and t_held < 0.001, (r_held, t_held)
    assert held.pixels > alone.pixels  # the support's pixels took part
    # the support counts only where it lands inside b's support mask: an empty one leaves the object alone
    none = refine_motion_direct(ga, da, obj_a, gb, db, obj_b, K, start, support_a=sup_a,
                                support_b=np.zeros_like(sup_b), support_weight=0.1)  # fmt: skip
    assert motion_change(none.T_b_a, alone.T_b_a, c)[0] < 1e-6


def test_extraction_passes_the_hand_as_support(monkeypatch: pytest.MonkeyPatch) -> None:
    """With hand masks on both frames the object's refinement gets them as the support (weight
    ``refine_hand_support``); 0 turns it off."""
    seq = small_sequence(seed=3)
    seen: list[float | None] = []
    original = extract_refine.refine_motion_direct

    def spy(*args, **kw):  # type: ignore[no-untyped-def]
        seen.append(kw.get("support_weight") if kw.get("support_a") is not None else None)
        return original(*args, **kw)

    monkeypatch.setattr(extract_refine, "refine_motion_direct", spy)
    rec = seq.recording
    if not all(rec.mask(MaskKind.HAND, f) is not None for f in range(2, 7)):
        pytest.skip("the synthetic sequence has no hand masks")
    trajectory.extract_trajectory(rec, trajectory.ExtractConfig(frames=5))
    # every step's first attempt (object + support); a rejected one's retry on object and hand has the hand at
    # full weight (refine_hand_photometric), a gated one's on the object alone none
    assert seen.count(0.1) >= 4 and set(seen) <= {0.1, 1.0, None}, seen
    seen.clear()
    trajectory.extract_trajectory(rec, trajectory.ExtractConfig(frames=5, refine_hand_support=0.0))
    assert seen and all(w is None for w in seen), seen


def _held_sequence(slip: float) -> object:
    """A 320x240, 12-frame demo: the hand holds the object from frame 2 to 10 (it moves 5 cm and turns 0.25 rad),
    turning about the object's vertical axis by ``slip`` rad per frame (0: a rigid grasp)."""
    from ditto_core.synthetic import SyntheticConfig, make_sequence

    return make_sequence(
        SyntheticConfig(
            width=320, height=240, fx=300, fy=300, num_frames=12, t_start=2, t_stop=10,
            motion_translation=(0.04, 0.01, 0.03), motion_rotation=(0.0, 0.2, 0.15), seed=3, hand_slip=slip,
        )
    )  # fmt: skip


def _chained(seq: object, traj: object) -> float:
    """Largest chained rotation error (rad) of ``traj`` against the sequence's true poses."""
    P, fr = traj.poses(), traj.frames  # type: ignore[attr-defined]
    T = seq.T_cam_body  # type: ignore[attr-defined]
    return max(
        rotation_angle((P[k] @ np.linalg.inv(P[0]))[:3, :3] @ (T[fr[k]] @ np.linalg.inv(T[fr[0]]))[:3, :3].T)
        for k in range(1, len(fr))
    )


def test_a_sliding_hand_is_not_used_as_support(monkeypatch: pytest.MonkeyPatch) -> None:
    """The hand slides 0.045 rad per frame about the object (a re-gripping human hand): as a support it drags the
    object's steps with it (chained ~0.06 rad), the gate (``refine_hand_gate``: the hand's own motion vs the
    supported result) drops it on every step and the chain is back to the object alone's (~0.002 rad). A rigid
    grasp passes the gate on every step and keeps the support's result."""
    slips: list[float] = []
    original = extract_refine.hand_slip

    def spy(*args, **kw):  # type: ignore[no-untyped-def]
        slips.append(original(*args, **kw))
        return slips[-1]

    monkeypatch.setattr(extract_refine, "hand_slip", spy)
    gate = trajectory.ExtractConfig().refine_hand_gate
    assert gate is not None
    sliding = _held_sequence(0.045)
    rec = sliding.recording
    alone = _chained(sliding, trajectory.extract_trajectory(rec, trajectory.ExtractConfig(refine_hand_support=0.0)))
    ungated = _chained(sliding, trajectory.extract_trajectory(rec, trajectory.ExtractConfig(refine_hand_gate=None)))
    assert not slips
    gated = _chained(sliding, trajectory.extract_trajectory(rec, trajectory.ExtractConfig()))
    assert ungated > 0.02, ungated  # the test can fail: the sliding hand as support is wrong
    assert gated < 0.005 and gated <= alone + 0.001, (gated, alone)
    # 1 frame per step, the hand turned 0.045 rad; measured 0.035-0.038 (the supported result follows it a little)
    assert len(slips) >= 6 and min(slips) > 1.5 * gate, slips
    slips.clear()
    rigid = _held_sequence(0.0)
    held = trajectory.extract_trajectory(rigid.recording, trajectory.ExtractConfig())
    assert len(slips) >= 6 and max(slips) < gate / 4, slips
    kept = trajectory.extract_trajectory(rigid.recording, trajectory.ExtractConfig(refine_hand_gate=None))
    np.testing.assert_allclose(np.asarray(held.poses()), np.asarray(kept.poses()), atol=1e-12)


def test_a_geometric_only_support_ignores_its_grey_values() -> None:
    """With ``support_photometric=0`` the support (the plain end of the cylinder, the hand) joins the point-to-plane
    term only: a shading change on it in b (a ramp of up to 60 grey levels away from the object, as a turning,
    untextured hand under a lamp shows) leaves the result bit-identical, while in the photometric term at full
    weight it moves it; the object's texture still recovers the spin."""
    phi, split = 0.08, -0.03
    ga, da, full_a = _cylinder(0.0, 1, plain_below=split)
    gb, db, full_b = _cylinder(phi, 2, plain_below=split)
    x = (np.arange(K.width) - K.cx) / K.fx * Z0
    plain = (x < split - 0.01)[None, :]
    obj_a, obj_b, sup_a, sup_b = full_a & ~plain, full_b & ~plain, full_a & plain, full_b & plain
    far = (x < split - 0.03)[None, :]  # 13+ px from the object: beyond the blurs' reach into the object's pixels
    ramp = np.where(sup_b & far, 60.0 * np.linspace(0.0, 1.0, K.height)[:, None], 0.0).astype(np.float32)
    true = _spin(phi)
    start = _spin(0.02) @ true
    pts, _ = lift_depth(da, K, obj_a)
    c = pts.mean(axis=0)

    def refine(gray_b: np.ndarray, photometric: float | None) -> DirectRefinement:
        return refine_motion_direct(ga, da, obj_a, gray_b, db, obj_b, K, start, support_a=sup_a, support_b=sup_b,
                                    support_weight=1.0, support_photometric=photometric)  # fmt: skip

    geo, geo_shaded = refine(gb, 0.0), refine(gb + ramp, 0.0)
    np.testing.assert_array_equal(geo.T_b_a, geo_shaded.T_b_a)
    assert geo.pixels > refine_motion_direct(ga, da, obj_a, gb, db, obj_b, K, start).pixels  # the support took part
    r_geo, t_geo = motion_change(geo.T_b_a, true, c)
    assert r_geo < 0.006 and t_geo < 0.001, (r_geo, t_geo)
    both, both_shaded = refine(gb, None), refine(gb + ramp, None)
    assert motion_change(both.T_b_a, both_shaded.T_b_a, c)[0] > 1e-4  # the test can fail: the ramp matters there


def test_a_too_small_object_is_refined_with_the_hand_in_the_geometric_term(monkeypatch: pytest.MonkeyPatch) -> None:
    """An object with fewer than ``refine_min_pixels`` core pixels is refined with the hand holding it at full
    weight: the object's masks with the hand as support at weight 1 and photometric factor
    ``refine_hand_photometric`` (0); at 1 it is the old object and hand masks' union without a support."""
    seq = small_sequence(seed=3)
    rec = seq.recording
    calls: list[tuple[float | None, float | None, int]] = []
    original = extract_refine.refine_motion_direct

    def spy(*args, **kw):  # type: ignore[no-untyped-def]
        sup = kw.get("support_a") is not None
        calls.append((kw.get("support_weight") if sup else None, kw.get("support_photometric"), int(args[2].sum())))
        return original(*args, **kw)

    monkeypatch.setattr(extract_refine, "refine_motion_direct", spy)
    if not all(rec.mask(MaskKind.HAND, f) is not None for f in range(2, 7)):
        pytest.skip("the synthetic sequence has no hand masks")
    objects = {int(rec.mask(MaskKind.OBJECT, f).sum()) for f in range(2, 7)}  # type: ignore[union-attr]
    # the object's cores (2702-3180 px after the erosion) are below 3500, object and hand's (>= 5094) above
    cfg = trajectory.ExtractConfig(frames=5, refine_min_pixels=3500)
    trajectory.extract_trajectory(rec, cfg)
    assert calls and all(c[:2] == (1.0, 0.0) and c[2] in objects for c in calls), calls
    calls.clear()
    trajectory.extract_trajectory(rec, trajectory.ExtractConfig(frames=5, refine_min_pixels=3500,
                                                                 refine_hand_photometric=1.0))  # fmt: skip
    assert calls and all(c[0] is None and c[2] > max(objects) for c in calls), calls
