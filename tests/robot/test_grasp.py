"""Antipodal grasps on single-view clouds: found where they exist, typed errors where they cannot."""

from dataclasses import replace

import numpy as np
import pytest

from ditto_core.errors import MissingWeights, NoReachableGrasp
from ditto_core.robot.grasp import ContactGraspNet, GraspConfig, rank_grasps, sample_antipodal_grasps


def _box_cloud(half: tuple[float, float, float], rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """The faces of a box standing on z = 0 (centred at the origin) that VIEW sees: top, -y and +x."""
    hx, hy, hz = half
    faces = [
        np.c_[rng.uniform(-hx, hx, n), rng.uniform(-hy, hy, n), np.full(n, 2 * hz)],
        np.c_[rng.uniform(-hx, hx, n), np.full(n, -hy), rng.uniform(0, 2 * hz, n)],
        np.c_[np.full(n, hx), rng.uniform(-hy, hy, n), rng.uniform(0, 2 * hz, n)],
    ]
    return np.concatenate(faces)


def _table(rng: np.random.Generator) -> np.ndarray:
    return np.c_[rng.uniform(-0.3, 0.3, 20000), rng.uniform(-0.3, 0.3, 20000), np.zeros(20000)]


VIEW = np.array([0.4, -0.7, 0.5])
CFG = GraspConfig(elevations_deg=(-90.0, -45.0), azimuths=8, rolls=6)


def test_grasps_on_a_small_box_are_collision_free_and_span_its_width() -> None:
    rng = np.random.default_rng(0)
    obj = _box_cloud((0.025, 0.04, 0.03), rng)
    scene = np.concatenate([obj, _table(rng)])
    grasps = sample_antipodal_grasps(obj, scene, viewpoint=VIEW, config=CFG)
    assert len(grasps) > 5
    best = grasps[0]
    assert best.approach[2] < -0.9  # top-down preferred
    assert abs(best.width - 0.05) < 0.006  # closes across the 5 cm side
    assert best.position[2] > 0.02  # fingertips stay above the table
    assert all(0 <= g.quality <= 1 for g in grasps)


def test_ranking_prefers_the_grasp_nearest_the_hand() -> None:
    rng = np.random.default_rng(1)
    obj = _box_cloud((0.02, 0.12, 0.025), rng)  # a long bar: grasps along its length
    scene = np.concatenate([obj, _table(rng)])
    grasps = sample_antipodal_grasps(obj, scene, viewpoint=VIEW, config=CFG)
    hand = np.array([0.0, 0.1, 0.06])
    ranked = rank_grasps(grasps, hand_position=hand)
    d = [np.linalg.norm(g.position - hand) for g in ranked]
    assert d[0] <= min(d) + CFG.rank_quality_weight


def test_too_wide_object_has_no_grasp() -> None:
    rng = np.random.default_rng(2)
    obj = _box_cloud((0.1, 0.1, 0.04), rng)  # 20 cm: wider than the 8 cm stroke
    scene = np.concatenate([obj, _table(rng)])
    # the arm stands on the camera's side: approaches from the hidden far side are not considered
    grasps = sample_antipodal_grasps(obj, scene, viewpoint=VIEW, config=CFG, reach_origin=np.array([0, -0.7, 0]))
    with pytest.raises(NoReachableGrasp):
        rank_grasps(grasps, hand_position=None)


def test_empty_cloud_raises() -> None:
    with pytest.raises(NoReachableGrasp, match="valid points"):
        sample_antipodal_grasps(np.zeros((0, 3)), np.zeros((0, 3)), viewpoint=np.zeros(3))


def test_contact_graspnet_needs_weights(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    monkeypatch.delenv("DITTO_CGN_WEIGHTS", raising=False)
    with pytest.raises(MissingWeights, match="DITTO_CGN_WEIGHTS"):
        ContactGraspNet()
    with pytest.raises(MissingWeights, match="nope.pt' \\(given\\) does not exist"):
        ContactGraspNet(tmp_path / "nope.pt")


def _ring_cloud(R: float, r: float, rng: np.random.Generator, n: int = 30000) -> np.ndarray:
    """A torus lying on z = 0 (a Hanoi ring: tube radius ``r`` around a circle of radius ``R``), the half of
    its surface facing up (what a camera above sees)."""
    t = rng.uniform(0, 2 * np.pi, n)
    a = rng.uniform(-np.pi / 2, np.pi / 2, n)  # around the tube, upper half (normals with z >= 0)
    rad = R + r * np.sin(a)
    return np.c_[rad * np.cos(t), rad * np.sin(t), r + r * np.cos(a)]


def test_ring_wider_than_the_stroke_is_grasped_across_its_tube_with_a_preshaped_opening() -> None:
    """An 8.8 cm ring: the wide-open fingers would hit its far side, so the hand opens only as far as the
    2 cm tube needs and closes across one side of the ring (not across the hole)."""
    rng = np.random.default_rng(4)
    obj = _ring_cloud(0.034, 0.01, rng)
    scene = np.concatenate([obj, _table(rng)])
    grasps = sample_antipodal_grasps(obj, scene, viewpoint=np.array([0.0, -0.3, 0.8]), config=CFG)
    assert grasps
    best = grasps[0]
    assert abs(best.width - 0.02) < 0.006  # across the tube
    assert best.opening < 0.06  # pre-shaped: the open fingers would reach the far side at 8 cm
    radial = float(np.hypot(best.position[0], best.position[1]))
    assert abs(radial - 0.034) < 0.008  # centred on the tube, not on the hole
    assert best.position[2] > 0.013  # the fingertips (1.15 cm past the tcp) stay off the table
    # without pre-shaping no grasp exists
    with pytest.raises(NoReachableGrasp):
        rank_grasps(
            sample_antipodal_grasps(
                obj, scene, viewpoint=np.array([0.0, -0.3, 0.8]), config=replace(CFG, preshape_clearance=1.0)
            ),
            hand_position=None,
        )
