"""Direct (photometric + point-to-plane) refinement of one step's motion, ditto_core.direct_alignment."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ditto_core.camera import lift_depth
from ditto_core.direct_alignment import motion_change, refine_motion_direct, se3_exp
from ditto_core.recording import MaskKind
from tests.core.synth import small_sequence


def _rotvec_matrix(w: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(w).as_matrix()


def test_se3_exp_is_rodrigues() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        w, v = rng.normal(size=3) * rng.uniform(0, 2), rng.normal(size=3)
        T = se3_exp(w, v)
        assert np.allclose(T[:3, :3], _rotvec_matrix(w), atol=1e-12)
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(T), 1.0)
        assert np.allclose(T[:3, 3], v) and np.allclose(T[3], [0, 0, 0, 1])
    assert np.allclose(se3_exp(np.zeros(3), np.zeros(3)), np.eye(4))


@pytest.fixture(scope="module")
def pair() -> dict[str, object]:
    seq = small_sequence(seed=5)
    rec = seq.recording
    a, b = 3, 4
    return {
        "gray_a": cv2.cvtColor(rec.rgb(a), cv2.COLOR_RGB2GRAY),
        "gray_b": cv2.cvtColor(rec.rgb(b), cv2.COLOR_RGB2GRAY),
        "depth_a": rec.depth(a),
        "depth_b": rec.depth(b),
        "mask_a": rec.mask(MaskKind.OBJECT, a),
        "mask_b": rec.mask(MaskKind.OBJECT, b),
        "K": rec.intrinsics,
        "true": seq.T_cam_body[b] @ np.linalg.inv(seq.T_cam_body[a]),
    }


def _centroid(p: dict[str, object]) -> np.ndarray:
    pts, _ = lift_depth(p["depth_a"], p["K"], p["mask_a"])  # type: ignore[arg-type]
    return pts.mean(axis=0)


@pytest.mark.parametrize("geometric_weight", [1.0, 0.0])
def test_refinement_recovers_the_true_motion_from_a_perturbed_start(
    pair: dict[str, object], geometric_weight: float
) -> None:
    true = pair["true"]
    assert isinstance(true, np.ndarray)
    c = _centroid(pair)
    # a start 0.03 rad and ~1.5 mm off (the size of DIS's error on fast benchmark steps), about the object
    D = se3_exp(np.array([0.01, -0.02, 0.02]), np.zeros(3))
    D[:3, 3] = c - D[:3, :3] @ c + np.array([0.001, -0.0005, 0.001])
    start = true @ D
    r0, t0 = motion_change(start, true, c)
    assert r0 > 0.025 and t0 > 0.001
    ref = refine_motion_direct(
        pair["gray_a"], pair["depth_a"], pair["mask_a"], pair["gray_b"], pair["depth_b"], pair["mask_b"],  # type: ignore[arg-type]
        pair["K"], start, geometric_weight=geometric_weight,  # type: ignore[arg-type]
    )  # fmt: skip
    r1, t1 = motion_change(ref.T_b_a, true, c)
    assert r1 < 0.004 and t1 < 0.0005, (r1, t1)
    assert ref.used > 0.5 * ref.pixels > 100
    assert np.allclose(ref.T_b_a[:3, :3] @ ref.T_b_a[:3, :3].T, np.eye(3), atol=1e-9)


def test_refinement_absorbs_a_brightness_change(pair: dict[str, object]) -> None:
    true = pair["true"]
    assert isinstance(true, np.ndarray)
    c = _centroid(pair)
    g_b = np.asarray(pair["gray_b"], dtype=np.float32) * 0.8 + 20.0  # b darker, with an offset
    start = true @ se3_exp(np.array([0.0, 0.0, 0.02]), np.zeros(3))
    ref = refine_motion_direct(
        pair["gray_a"], pair["depth_a"], pair["mask_a"], g_b, pair["depth_b"], pair["mask_b"],  # type: ignore[arg-type]
        pair["K"], start,  # type: ignore[arg-type]
    )  # fmt: skip
    r1, t1 = motion_change(ref.T_b_a, true, c)
    assert r1 < 0.004 and t1 < 0.0005, (r1, t1)
    assert abs(ref.gain - 0.8) < 0.05 and abs(ref.bias - 20.0) < 8.0


def test_too_few_pixels_return_the_start_unchanged(pair: dict[str, object]) -> None:
    m = np.zeros_like(pair["mask_a"])  # type: ignore[arg-type]
    m[100:103, 100:103] = True
    start = se3_exp(np.array([0.0, 0.01, 0.0]), np.array([0.01, 0.0, 0.0]))
    ref = refine_motion_direct(
        pair["gray_a"], pair["depth_a"], m, pair["gray_b"], pair["depth_b"], pair["mask_b"],  # type: ignore[arg-type]
        pair["K"], start,  # type: ignore[arg-type]
    )  # fmt: skip
    assert np.array_equal(ref.T_b_a, start) and ref.iterations == 0


def test_refinement_options_are_validated() -> None:
    from ditto_core.errors import InvalidConfig
    from ditto_core.trajectory import ExtractConfig

    for bad in ({"refine_min_pixels": -1}, {"refine_max_rotation": 0.0}, {"refine_max_translation": -0.01}):
        with pytest.raises(InvalidConfig, match="refine_"):
            ExtractConfig(**bad)  # type: ignore[arg-type]
    assert ExtractConfig().to_dict()["refine"] is True


def test_organised_cloud_is_the_cross_product_of_central_differences() -> None:
    """Points and normals per component equal the array formulas (np.cross, np.linalg.norm) bit for bit."""
    from ditto_core.camera import Intrinsics, valid_depth
    from ditto_core.direct_alignment import _organised_cloud

    rng = np.random.default_rng(3)
    K = Intrinsics(fx=500.0, fy=510.0, cx=320.0, cy=240.0, width=640, height=480)
    depth = (0.6 + 0.05 * rng.random((40, 50))).astype(np.float32)
    depth[rng.random(depth.shape) < 0.05] = np.nan
    depth[5:9, 10:14] = 0.0
    ok = valid_depth(depth)
    d = np.where(ok, depth, 0.0).astype(np.float32)
    d = cv2.GaussianBlur(d, (0, 0), 1.0) / np.maximum(cv2.GaussianBlur(ok.astype(np.float32), (0, 0), 1.0), 1e-6)
    d = d.astype(np.float32)
    d[~ok] = np.nan
    uu, vv = np.meshgrid(np.arange(50, dtype=np.float32) + 7, np.arange(40, dtype=np.float32) + 11)
    P_ref = np.dstack([(uu - K.cx) / K.fx * d, (vv - K.cy) / K.fy * d, d]).astype(np.float32)
    du, dv = np.full_like(P_ref, np.nan), np.full_like(P_ref, np.nan)
    du[:, 1:-1], dv[1:-1] = P_ref[:, 2:] - P_ref[:, :-2], P_ref[2:] - P_ref[:-2]
    N_ref = np.cross(du, dv)
    N_ref /= np.maximum(np.linalg.norm(N_ref, axis=2, keepdims=True), 1e-12)
    P, N = _organised_cloud(depth, K, 7, 11)
    assert P.dtype == N.dtype == np.float32 and P.shape == N.shape == (40, 50, 3)
    assert np.array_equal(P, P_ref, equal_nan=True) and np.array_equal(N, N_ref, equal_nan=True)
    # a point's channels and a normal's are NaN together (the refinement tests one channel)
    assert np.array_equal(np.isnan(P).any(axis=2), np.isnan(P).all(axis=2))
    assert np.array_equal(np.isnan(N).any(axis=2), np.isnan(N).all(axis=2))


def test_refinement_is_the_same_wherever_the_object_lies_in_the_image(pair: dict[str, object]) -> None:
    """The refinement works on the masks' boxes: embedding both frames in a larger image (the object away from
    every border, the intrinsics' principal point moved with it) changes nothing but the pixel offsets."""
    from ditto_core.camera import Intrinsics

    K = pair["K"]
    assert isinstance(K, Intrinsics)
    true = pair["true"]
    assert isinstance(true, np.ndarray)
    start = se3_exp(np.array([0.01, -0.008, 0.006]), np.array([0.002, -0.001, 0.0015])) @ true
    dx, dy = 37, 21

    def big(x: np.ndarray, fill: object) -> np.ndarray:
        out = np.full((x.shape[0] + 60, x.shape[1] + 80, *x.shape[2:]), fill, dtype=x.dtype)
        out[dy : dy + x.shape[0], dx : dx + x.shape[1]] = x
        return out

    K2 = Intrinsics(fx=K.fx, fy=K.fy, cx=K.cx + dx, cy=K.cy + dy, width=K.width + 80, height=K.height + 60)
    keys = ("gray_a", "depth_a", "mask_a", "gray_b", "depth_b", "mask_b")
    fills = {"gray_a": 0, "gray_b": 0, "depth_a": np.nan, "depth_b": np.nan, "mask_a": False, "mask_b": False}
    small = refine_motion_direct(*(pair[k] for k in keys), K, start)  # type: ignore[arg-type]
    large = refine_motion_direct(*(big(pair[k], fills[k]) for k in keys), K2, start)  # type: ignore[arg-type]
    assert small.iterations == large.iterations and small.used == large.used
    assert np.array_equal(small.sample + [dx, dy], large.sample)
    assert np.allclose(small.T_b_a, large.T_b_a, atol=1e-9)


def test_a_looser_stop_runs_fewer_iterations_and_stays_close(pair: dict[str, object]) -> None:
    true = pair["true"]
    assert isinstance(true, np.ndarray)
    c = _centroid(pair)
    start = true @ se3_exp(np.array([0.01, -0.02, 0.02]), np.zeros(3))
    args = (pair["gray_a"], pair["depth_a"], pair["mask_a"], pair["gray_b"], pair["depth_b"], pair["mask_b"],
            pair["K"], start)  # fmt: skip
    every = refine_motion_direct(*args, stop_rotation=0.0, stop_translation=0.0)  # type: ignore[arg-type]
    tight = refine_motion_direct(*args)  # type: ignore[arg-type]
    loose = refine_motion_direct(*args, stop_rotation=5e-4, stop_translation=5e-5)  # type: ignore[arg-type]
    assert every.iterations == 16  # two passes of 8, never stopped early
    assert loose.iterations < every.iterations and loose.iterations <= tight.iterations <= every.iterations
    for ref in (tight, loose):
        r, t = motion_change(ref.T_b_a, true, c)
        assert r < 0.004 and t < 0.0005, (r, t)


def test_large_regions_sample_fewer_pixels() -> None:
    from ditto_core.errors import InvalidConfig
    from ditto_core.trajectory import ExtractConfig, refine_options

    cfg = ExtractConfig()
    assert refine_options(cfg, 15000) == {"stop_rotation": 5e-4, "stop_translation": 5e-5}
    assert refine_options(cfg, 15001)["max_pixels"] == 1000
    assert "max_pixels" not in refine_options(ExtractConfig(refine_large_above=None), 10**6)
    # explicit refine_options win over the size rule
    assert refine_options(ExtractConfig(refine_options={"max_pixels": 3000}), 10**6)["max_pixels"] == 3000
    # never fewer than refine_min_pixels (every object-alone refinement would count as too small)
    assert refine_options(ExtractConfig(refine_large_pixels=500), 10**6)["max_pixels"] == 550
    assert refine_options(ExtractConfig(refine_large_pixels=300, refine_min_pixels=300), 10**6)["max_pixels"] == 300
    for bad in ({"refine_large_pixels": 5}, {"refine_large_above": -1}, {"refine_stop_rotation": -1.0}):
        with pytest.raises(InvalidConfig, match="refine_"):
            ExtractConfig(**bad)  # type: ignore[arg-type]
