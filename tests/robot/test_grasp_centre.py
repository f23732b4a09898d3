"""The ranking's mass-centre term: a closing line far off the object's centre costs hand distance."""

import numpy as np
import pytest

from ditto_core.robot.grasp import Grasp, GraspConfig, closing_line_offset, mass_centre_estimate, rank_grasps


def _seen_box(centre: np.ndarray, half: tuple[float, float, float], yaw: float, n: int = 3000) -> np.ndarray:
    """The faces of a box standing on the table (bottom at centre z - hz) a camera above -y sees: top, -y, +x."""
    rng = np.random.default_rng(0)
    hx, hy, hz = half
    faces = [
        np.c_[rng.uniform(-hx, hx, n), rng.uniform(-hy, hy, n), np.full(n, hz)],
        np.c_[rng.uniform(-hx, hx, n), np.full(n, -hy), rng.uniform(-hz, hz, n)],
        np.c_[np.full(n, hx), rng.uniform(-hy, hy, n), rng.uniform(-hz, hz, n)],
    ]
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.concatenate(faces) @ R.T + centre


def _top_down(p: tuple[float, float, float], closing: tuple[float, float, float]) -> Grasp:
    """A top-down grasp at ``p`` closing along ``closing`` (horizontal): tool z down, y the closing axis."""
    y = np.asarray(closing, dtype=np.float64)
    y /= np.linalg.norm(y)
    z = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([np.cross(y, z), y, z], axis=1)
    T[:3, 3] = p
    return Grasp(T, width=0.06, quality=0.6, depth=0.016)


def test_the_mass_centre_of_a_seen_box_is_its_middle_not_the_mean_of_its_seen_faces() -> None:
    centre = np.array([0.5, 0.1, 0.04])
    pts = _seen_box(centre, (0.022, 0.03, 0.02), yaw=0.5)
    est = mass_centre_estimate(pts)
    assert np.linalg.norm(est - centre) < 0.002
    assert np.linalg.norm(pts.mean(axis=0) - centre) > 0.006  # the mean leans towards the seen faces


def test_closing_line_offset_is_the_distance_to_the_line_not_to_the_tcp() -> None:
    g = _top_down((0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    assert closing_line_offset(g, np.array([0.0, 0.05, 0.0])) == pytest.approx(0.0, abs=1e-12)  # on the line
    assert closing_line_offset(g, np.array([0.03, 0.05, -0.04])) == pytest.approx(0.05)  # 3 cm along x, 4 below


def test_the_centre_term_prefers_a_closing_line_through_the_centre_over_a_corner_pinch_nearer_the_hand() -> None:
    centre = np.array([0.0, 0.0, 0.03])
    hand = np.array([0.02, 0.0, 0.05])
    through = _top_down((0.0, 0.0, 0.03), (0.0, 1.0, 0.0))  # 2 cm from the hand, its line through the centre
    corner = _top_down((0.02, 0.0, 0.04), (0.0, 1.0, 0.0))  # 1 cm from the hand, its line 2.2 cm off the centre
    assert rank_grasps([through, corner], hand_position=hand)[0] is corner  # the paper's ranking alone
    ranked = rank_grasps([through, corner], hand_position=hand, centre=centre)
    assert ranked[0] is through
    # the term is a cost in metres of hand distance: weighted down, the nearer grasp wins again
    low = GraspConfig(rank_centre_weight=0.2)
    assert rank_grasps([through, corner], hand_position=hand, centre=centre, config=low)[0] is corner
