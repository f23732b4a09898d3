"""The other side of a part turned away from the camera (a door past edge-on): normals and back-side pixels."""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics, lift_pixels
from ditto_core.segment.propagate import render_points
from ditto_core.segment.revealed import point_normals, reveal_back_side

K = Intrinsics(200.0, 200.0, 79.5, 59.5, 160, 120)


def _plate() -> tuple[np.ndarray, np.ndarray]:
    """A door front at 1 m facing the camera: (N, 3) points of pixels 40 <= u < 120, 20 <= v < 100 and its mask."""
    us, vs = np.meshgrid(np.arange(40, 120), np.arange(20, 100))
    uv = np.stack([us.ravel(), vs.ravel()], axis=1).astype(np.float64)
    mask = np.zeros((K.height, K.width), dtype=bool)
    mask[20:100, 40:120] = True
    return lift_pixels(uv, np.full(uv.shape[0], 1.0), K), mask


def _turn(points: np.ndarray, angle: float) -> np.ndarray:
    """(4, 4) rotation by ``angle`` about the vertical axis through the plate's centre."""
    c = points.mean(axis=0)
    T = np.eye(4)
    T[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
    T[:3, 3] = c - T[:3, :3] @ c
    return T


def test_point_normals_of_a_plane_face_the_camera() -> None:
    P, _ = _plate()
    n = point_normals(P)
    assert np.allclose(n, [0, 0, -1], atol=1e-6)


def test_the_other_side_is_revealed_only_where_the_model_faces_away() -> None:
    P, _ = _plate()
    n = point_normals(P)
    kw = {"close": 5, "on_tolerance": 0.005, "tolerance": 0.02, "slab": 0.05}
    for angle, expect in ((0.0, False), (0.4, False), (np.pi - 0.3, True)):
        T = _turn(P, angle)
        Q = P @ T[:3, :3].T + T[:3, 3]
        nq = n @ T[:3, :3].T
        sil, zb = render_points(Q, K, 5)
        thin = np.where(sil, zb - 0.003, np.nan)  # the door's other face, 3 mm in front of the turned front
        on, front = reveal_back_side(Q, nq, zb, thin, K, **kw)
        assert (on.sum() > 0.8 * sil.sum()) == expect and not front.any()
        thick = np.where(sil, zb - 0.045, np.nan)  # a thicker part's other side, past the rendered test (4 cm at 1 m)
        on, front = reveal_back_side(Q, nq, zb, thick, K, **kw)
        assert (front.sum() > 0.8 * sil.sum()) == expect and not on.any()
        hand = np.where(sil, zb - 0.2, np.nan)  # something 20 cm in front (an arm) is no side of the part
        on, front = reveal_back_side(Q, nq, zb, hand, K, **kw)
        assert not on.any() and not front.any()
    # a few points with flipped normals (an edge, a handle) on a plate still facing the camera reveal nothing
    flipped = n.copy()
    flipped[::10] *= -1
    sil, zb = render_points(P, K, 5)
    on, front = reveal_back_side(P, flipped, zb, np.where(sil, zb - 0.003, np.nan), K, **kw)
    assert not on.any() and not front.any()
