"""The warp's tabletop registration (ditto_core.registration) on the procedural scene, against its ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.correspondence.base import Correspondences
from ditto_core.documents import TrajDocument, WarpedDocument
from ditto_core.errors import InvalidConfig, WarpFailed
from ditto_core.recording import MaskKind, Recording, TimeSteps
from ditto_core.registration import register_on_table, score_transform
from ditto_core.rigid import rotation_angle, transform_points
from ditto_core.segment.tabletop import fit_table_plane
from ditto_core.synthetic import LiveScene, SyntheticSequence, make_live_scene
from ditto_core.trajectory import ExtractConfig, extract_trajectory
from ditto_core.warp import WarpConfig, warp_trajectory

from .synth import first_view


@pytest.fixture(scope="module")
def traj(seq: SyntheticSequence) -> TrajDocument:
    return extract_trajectory(seq.recording, ExtractConfig(frames=3))


class _Nothing:
    """A matcher that finds nothing: the registration must do without feature matches."""

    name = "nothing"

    def __call__(self, a: np.ndarray, b: np.ndarray, m: np.ndarray) -> Correspondences:
        return Correspondences.empty()


def _err(T_est: np.ndarray, T_true: np.ndarray, at: np.ndarray) -> tuple[float, float]:
    d = transform_points(T_est, at[None]) - transform_points(T_true, at[None])
    return float(np.linalg.norm(d)), rotation_angle(T_est[:3, :3].T @ T_true[:3, :3])


@pytest.mark.slow
@pytest.mark.parametrize("yaw", [0.7, 1.05, 1.57])  # 40, 60, 90 deg: SIFT and XFeat keep < 12 inliers here
def test_large_turns_warp_by_registration(seq: SyntheticSequence, traj: TrajDocument, yaw: float) -> None:
    live = make_live_scene(
        seq, object_shift=(0.06, -0.08), object_yaw=yaw, secondary_shift=(-0.06, 0.08), secondary_yaw=0.7
    )
    w = warp_trajectory(traj, seq.recording, live.recording, WarpConfig(method="sift"))
    assert w.match_source["object"] == "registration"
    assert live.T_live_demo_secondary is not None and w.T_live_demo_secondary is not None
    eo = _err(np.asarray(w.T_live_demo_object), live.T_live_demo_object, seq.T_cam_body[0][:3, 3])
    assert seq.T_cam_secondary is not None
    es = _err(np.asarray(w.T_live_demo_secondary), live.T_live_demo_secondary, seq.T_cam_secondary[:3, 3])
    # the warp target: < 1 cm / 0.05 rad
    assert eo[0] < 0.005 and eo[1] < 0.05, f"object {eo[0] * 1000:.1f} mm / {eo[1]:.3f} rad"
    assert es[0] < 0.005 and es[1] < 0.05, f"secondary {es[0] * 1000:.1f} mm / {es[1]:.3f} rad"
    rep = w.object_match
    assert rep["fitness"] >= 0.6 and rep["violation"] <= 0.12 and 0 < rep["confidence"] <= 1
    assert WarpedDocument.model_validate_json(w.model_dump_json()) == w
    # without the registration the same warp fails (the old behaviour), with the matcher's reason
    with pytest.raises(WarpFailed, match="inliers|correspondences"):
        warp_trajectory(traj, seq.recording, live.recording, WarpConfig(method="sift", registration="off"))


@pytest.mark.slow
def test_registration_needs_no_matches(seq: SyntheticSequence, traj: TrajDocument) -> None:
    live = make_live_scene(seq, object_shift=(0.05, -0.04), object_yaw=0.7, secondary_yaw=0.3)
    w = warp_trajectory(traj, seq.recording, live.recording, matcher=_Nothing())
    assert w.match_source == {"object": "registration", "secondary": "registration"}
    eo = _err(np.asarray(w.T_live_demo_object), live.T_live_demo_object, seq.T_cam_body[0][:3, 3])
    assert eo[0] < 0.005 and eo[1] < 0.05
    assert any("tabletop registration" in m for m in w.warnings)


def test_scores_separate_truth_from_wrong_poses(seq: SyntheticSequence, live_turned: LiveScene) -> None:
    demo = seq.recording
    live = live_turned
    dv = first_view(demo, segments=False)
    lv = first_view(live.recording, segments=True)
    mask = demo.require_mask(MaskKind.OBJECT, 0)
    good = score_transform(dv, mask, lv, live.T_live_demo_object)
    assert good is not None and good.accepted
    assert good.fitness > 0.9 and good.violation < 0.05 and good.photometric > 0.5
    # 4 cm off on the table: the moved points float in observed free space or miss the object
    off = live.T_live_demo_object.copy()
    off[:3, 3] += 0.04 * lv.E[:, 0]
    bad = score_transform(dv, mask, lv, off)
    assert bad is not None and not bad.accepted and bad.score < good.score - 0.5
    # the search itself, started far from the truth, finds it
    reg = register_on_table(dv, mask, lv)
    assert reg is not None and reg.accepted
    e, a = _err(reg.T_b_a, live.T_live_demo_object, seq.T_cam_body[0][:3, 3])
    assert e < 0.005 and a < 0.05


def _empty_table(live: Recording) -> Recording:
    """The live view with every object removed: depth of the fitted table plane, a plain grey image."""
    K = live.intrinsics
    d = live.depth(0)
    plane = fit_table_plane(d, K)
    u, v = np.meshgrid(np.arange(K.width, dtype=np.float64), np.arange(K.height, dtype=np.float64))
    ray = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = -plane.offset / (ray @ plane.normal)
    z = np.where(z > 0, z, np.nan).astype(np.float32)
    rgb = np.full((K.height, K.width, 3), 128, np.uint8)
    return Recording(
        intrinsics=K, num_frames=1, time_steps=TimeSteps(), load_rgb=lambda i: rgb.copy(),
        load_depth=lambda i: z.copy(), load_mask=lambda k, i: None, source="<empty table>", layout="arrays",
    )  # fmt: skip


def test_nothing_convincing_raises_clearly(seq: SyntheticSequence, traj: TrajDocument) -> None:
    live = _empty_table(make_live_scene(seq).recording)
    with pytest.raises(WarpFailed, match=r"only 0 correspondences.*tabletop registration"):
        warp_trajectory(traj, seq.recording, live, matcher=_Nothing())


def test_config_and_backwards_compatible_document() -> None:
    with pytest.raises(InvalidConfig, match="valid options are off, fallback, always"):
        WarpConfig(registration="sometimes")  # type: ignore[arg-type]
    assert WarpConfig().registration == "fallback"
    # a WARPED document written before match_source existed still validates
    eye = np.eye(4).tolist()
    old = WarpedDocument.model_validate(
        {
            "frames": [0],
            "T_cam_object": [eye],
            "T_cam_object_object_anchored": [eye],
            "T_live_demo_object": eye,
            "alpha": [1.0],
            "mixing": "none",
            "method": "xfeat",
            "intrinsics": {"fx": 1.0, "fy": 1.0, "cx": 0.0, "cy": 0.0, "width": 2, "height": 2},
        }
    )
    assert old.match_source == {}


def _box_surface(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals on the 4 sides and the top of an 8 x 6 x 12 cm box standing at the origin."""
    half = np.array([0.04, 0.03, 0.06])
    face = rng.integers(0, 5, n)
    p = rng.uniform(-1, 1, (n, 3)) * half
    nrm = np.zeros((n, 3))
    for f, (axis, sign) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1), (2, 1)]):
        sel = face == f
        p[sel, axis] = sign * half[axis]
        nrm[sel, axis] = sign
    p[:, 2] += half[2]
    return p, nrm


def test_batched_icp_recovers_yaw_and_shift() -> None:
    from scipy.spatial import cKDTree

    from ditto_core.registration import RegistrationConfig, _icp, _rz

    rng = np.random.default_rng(0)
    src, src_n = _box_surface(rng, 400)
    tgt, tgt_n = _box_surface(rng, 3000)
    yaw_true, shift_true = 0.25, np.array([0.012, -0.008])
    tgt = np.einsum("ij,nj->ni", _rz(np.asarray(yaw_true)), tgt)
    tgt[:, :2] += shift_true
    tgt_n = np.einsum("ij,nj->ni", _rz(np.asarray(yaw_true)), tgt_n)
    eye = np.array([0.0, -0.5, 0.4])  # every face but the back one is seen
    cfg = RegistrationConfig(icp_iterations=30)
    yaws, shifts = _icp(src, src_n, eye, cKDTree(tgt), tgt, tgt_n, np.array([0.0, 0.1]), np.zeros((2, 2)), cfg)
    for y, s in zip(yaws, shifts, strict=True):  # both hypotheses converge to the truth
        assert abs(y - yaw_true) < 2e-3 and np.linalg.norm(s - shift_true) < 1e-3, (y, s)


@pytest.mark.parametrize(
    ("iterations", "distances", "schedule", "coarse"),
    [
        (20, (0.03, 0.015, 0.008), [0.03] * 6 + [0.015] * 6 + [0.008] * 8, 12),
        (4, (0.03, 0.01), [0.03, 0.03, 0.01, 0.01], 2),
        (2, (0.03, 0.015, 0.008), [0.03, 0.015], 2),  # fewer iterations than distances: the finest never comes
        (3, (0.01,), [0.01] * 3, 0),
    ],
)
def test_icp_schedule(iterations: int, distances: tuple[float, ...], schedule: list[float], coarse: int) -> None:
    from ditto_core.registration import RegistrationConfig, _icp_schedule

    cfg = RegistrationConfig(icp_iterations=iterations, icp_distances=distances)
    assert _icp_schedule(cfg) == (schedule, coarse)


def test_staged_icp_is_one_icp_when_no_hypotheses_merge() -> None:
    """Split where the finest distance begins, the two stages run the same iterations as one call."""
    from scipy.spatial import cKDTree

    from ditto_core.registration import RegistrationConfig, _icp, _rz, _staged_icp

    rng = np.random.default_rng(1)
    src, src_n = _box_surface(rng, 300)
    tgt, tgt_n = _box_surface(rng, 2000)
    tgt = np.einsum("ij,nj->ni", _rz(np.asarray(0.4)), tgt) + np.array([0.01, 0.0, 0.0])
    tgt_n = np.einsum("ij,nj->ni", _rz(np.asarray(0.4)), tgt_n)
    eye, tree = np.array([0.0, -0.5, 0.4]), cKDTree(tgt)
    cfg = RegistrationConfig(icp_iterations=20)
    yaw0, shift0 = np.array([0.0, 2.5]), np.zeros((2, 2))  # two starts that stay apart
    y1, s1 = _icp(src, src_n, eye, tree, tgt, tgt_n, yaw0, shift0, cfg)
    y2, s2 = _staged_icp(src, src_n, eye, tree, tgt, tgt_n, yaw0, shift0, cfg)
    np.testing.assert_array_equal(y1, y2)
    np.testing.assert_array_equal(s1, s2)


def test_plane_frame_parametrisation_round_trip(seq: SyntheticSequence, live_turned: LiveScene) -> None:
    from ditto_core.registration import _camera_transform, _yaw_shift

    demo = seq.recording
    live = live_turned.recording
    dv = first_view(demo, segments=False)
    lv = first_view(live, segments=True)
    E = lv.E
    np.testing.assert_allclose(E.T @ E, np.eye(3), atol=1e-12)
    assert np.linalg.det(E) > 0 and abs(lv.plane.height(lv.origin[None])[0]) < 1e-9
    for yaw, shift in [(0.0, np.zeros(2)), (0.7, np.array([0.05, -0.04])), (-2.5, np.array([-0.1, 0.2]))]:
        T = _camera_transform(dv, lv, yaw, shift)
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        y2, s2 = _yaw_shift(dv, lv, T)
        assert abs((y2 - yaw + np.pi) % (2 * np.pi) - np.pi) < 1e-9 and np.allclose(s2, shift, atol=1e-12)
        # a point on the demo table stays on the live table (the tabletop prior)
        foot = dv.origin + 0.1 * dv.E[:, 0] + 0.05 * dv.E[:, 1]
        assert abs(lv.plane.height(transform_points(T, foot[None]))[0]) < 1e-9


def test_registration_plane_fit_is_deterministic(seq: SyntheticSequence, live_turned: LiveScene) -> None:
    """The registration's table planes are the seeded numpy fit: the same views, the same transform, bitwise
    (open3d's parallel segment_plane returned one of two planes from call to call, even single-threaded)."""
    from ditto_core.registration import RegistrationConfig

    assert RegistrationConfig().tabletop.plane_fit == "numpy"
    rec = live_turned.recording
    planes = {tuple(first_view(rec, segments=True).plane.normal) for _ in range(5)}
    assert len(planes) == 1
    mask = seq.recording.require_mask(MaskKind.OBJECT, 0)
    Ts = [
        register_on_table(first_view(seq.recording, segments=False), mask, first_view(rec, segments=True))
        for _ in range(2)
    ]
    assert Ts[0] is not None and Ts[1] is not None
    np.testing.assert_array_equal(Ts[0].T_b_a, Ts[1].T_b_a)


@pytest.mark.slow
@pytest.mark.parametrize("tilt,lift", [(1e-5, 0.0), (1e-3, 0.0), (0.0, 1e-4)])
def test_tiny_plane_change_keeps_the_answer(
    seq: SyntheticSequence, traj: TrajDocument, monkeypatch: pytest.MonkeyPatch, tilt: float, lift: float
) -> None:
    """The 60 deg case (a near-symmetric box: the right yaw and its 180 deg flip fit the depth alike) keeps its
    answer, with a clear score margin, when both views' table planes tilt by ``tilt`` rad or lift by ``lift`` m."""
    import ditto_core.registration_views as rv
    from ditto_core.registration_views import clear_demo_views
    from ditto_core.segment import tabletop

    live = make_live_scene(
        seq, object_shift=(0.06, -0.08), object_yaw=1.05, secondary_shift=(-0.06, 0.08), secondary_yaw=0.7
    )
    orig = tabletop.fit_table_plane

    def tilted(*args: object, **kwargs: object) -> tabletop.Plane:
        p = orig(*args, **kwargs)  # type: ignore[arg-type]
        axis = np.cross(p.normal, [0.0, 0.0, 1.0])
        axis /= np.linalg.norm(axis)
        n = p.normal * np.cos(tilt) + np.cross(axis, p.normal) * np.sin(tilt)
        return tabletop.Plane(normal=n, offset=p.offset + lift, inlier_ratio=p.inlier_ratio)

    results = []
    for patched in (False, True):
        if patched:
            monkeypatch.setattr(tabletop, "fit_table_plane", tilted)
            monkeypatch.setattr(rv, "fit_table_plane", tilted)
        clear_demo_views()
        w = warp_trajectory(traj, seq.recording, live.recording, WarpConfig(method="sift"))
        assert w.match_source["object"] == "registration"
        eo = _err(np.asarray(w.T_live_demo_object), live.T_live_demo_object, seq.T_cam_body[0][:3, 3])
        assert eo[0] < 0.005 and eo[1] < 0.05, f"object {eo[0] * 1000:.1f} mm / {eo[1]:.3f} rad"
        # the runner-up (the 180 deg flip) trails by a clear margin, not a knife edge
        assert w.object_match["margin"] > 0.1, w.object_match
        results.append(np.asarray(w.T_live_demo_object))
    clear_demo_views()
    e = _err(results[1], results[0], seq.T_cam_body[0][:3, 3])
    assert e[0] < 0.003 and e[1] < 0.01, e
