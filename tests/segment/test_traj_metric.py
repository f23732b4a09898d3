"""The segmentation evaluation's trajectory metric: chained motions, not poses, so the origin cancels."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ditto_core.segment.evaluate import _traj_error, loses_at_most, motion_error, origin_offset


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def _pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


class _GT:
    """The part of GroundTruth the metric reads: body poses, visible centroids, motion(a, b)."""

    def __init__(self, n: int = 8) -> None:
        self.T_cam_object = np.stack(
            [_pose(_rot([0.3, 1.0, 0.2], 0.08 * i), np.array([0.02 * i, -0.01 * i, 0.6 + 0.005 * i])) for i in range(n)]
        )
        # the visible centroid sits 3 cm off the body origin
        self.object_centroid_cam = np.stack([T[:3, :3] @ [0.03, 0.0, 0.01] + T[:3, 3] for T in self.T_cam_object])

    def motion(self, a: int, b: int) -> np.ndarray:
        return self.T_cam_object[b] @ np.linalg.inv(self.T_cam_object[a])


def _traj(gt: _GT, frames: list[int], origin: np.ndarray, extra: dict[int, np.ndarray] | None = None):
    """A trajectory with the GT motions chained from an object frame at ``origin`` (camera orientation); ``extra``
    composes an error motion onto the chained motion of some frames."""
    T0 = _pose(np.eye(3), origin)
    poses = []
    for f in frames:
        M = gt.motion(frames[0], f)
        if extra and f in extra:
            M = extra[f] @ M
        poses.append(M @ T0)
    return SimpleNamespace(frames=frames, T_cam_object=[p.tolist() for p in poses])


def test_perfect_motion_with_a_shifted_origin_scores_zero() -> None:
    gt = _GT()
    frames = [1, 2, 4, 5, 7]
    pts = gt.object_centroid_cam[1] + np.random.default_rng(0).normal(0, 0.03, (200, 3))
    shift = np.array([0.012, -0.004, 0.007])  # another mask's centroid: 1.4 cm off the GT one
    tr = _traj(gt, frames, gt.object_centroid_cam[1] + shift)
    me = motion_error(tr, gt, pts)
    assert me["point_m"] < 1e-12 and me["rotation_rad"] < 1e-6
    assert abs(origin_offset(tr, gt) - np.linalg.norm(shift)) < 1e-12
    # the pose comparison it replaces charges the full shift at every frame
    assert abs(_traj_error(tr, gt)[0] - np.linalg.norm(shift)) < 1e-9


def test_motion_error_measures_a_known_error() -> None:
    gt = _GT()
    frames = [0, 3, 6]
    pts = gt.object_centroid_cam[0][None, :] + np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]])
    # frame 6 is off by a 2 mm translation: mean over the three frames (0, 0, 2 mm)
    tr = _traj(gt, frames, np.zeros(3), {6: _pose(np.eye(3), np.array([0.0, 0.002, 0.0]))})
    me = motion_error(tr, gt, pts)
    assert abs(me["point_m"] - 0.002 / 3) < 1e-9
    assert max(me["point_per_frame_m"][:2]) < 1e-12 and me["rotation_rad"] < 1e-6
    # frame 3 rotated by 0.03 rad about z through the first point: that point stays, the other moves 1.5 mm
    c = gt.object_centroid_cam[3]  # where the first point is at frame 3 (same body point as at frame 0)
    E = _pose(_rot([0, 0, 1], 0.03), c - _rot([0, 0, 1], 0.03) @ c)
    tr = _traj(gt, frames, np.array([0.5, 0.5, 0.5]), {3: E})
    me = motion_error(tr, gt, pts)
    lever = gt.motion(0, 3)[:3, :3] @ [0.05, 0.0, 0.0]  # the second point's offset at frame 3
    d = 2 * np.linalg.norm(lever[:2]) * np.sin(0.015)  # its chord when turned by 0.03 rad about z
    assert abs(me["point_per_frame_m"][1] - d / 2) < 1e-9
    assert abs(me["rotation_rad"] - 0.03 / 3) < 1e-9


def test_loses_at_most_20_percent() -> None:
    assert loses_at_most(1.0, 1.2) and loses_at_most(1.0, 0.5)
    assert not loses_at_most(1.0, 1.21)
    assert not loses_at_most(0.0, 1e-6)


def test_small_rotation_errors_are_measured_not_lost_in_the_arccos() -> None:
    """Angles come from rigid.rotation_angle (atan2 of sine and cosine): exact near 0, where arccos of the
    trace has ~1e-8 rad of rounding noise, more than the error to measure."""
    gt = _GT()
    frames = [1, 2, 4, 5, 7]
    pts = gt.object_centroid_cam[1] + np.random.default_rng(0).normal(0, 0.03, (200, 3))
    centre = gt.object_centroid_cam[4]
    err = _pose(_rot([0.0, 0.0, 1.0], 1e-7), centre - _rot([0.0, 0.0, 1.0], 1e-7) @ centre)  # about the centroid
    perfect = _traj(gt, frames, gt.object_centroid_cam[1])
    assert motion_error(perfect, gt, pts)["rotation_rad"] < 1e-12
    me = motion_error(_traj(gt, frames, gt.object_centroid_cam[1], extra={4: err}), gt, pts)
    np.testing.assert_allclose(me["rotation_rad"], 1e-7 / len(frames), rtol=1e-6)
    _, r = _traj_error(_traj(gt, frames, gt.object_centroid_cam[1], extra={4: err}), gt)
    np.testing.assert_allclose(r, 1e-7 / len(frames), rtol=1e-6)


def test_summary_counts_the_rotation_on_its_own() -> None:
    from ditto_core.segment.evaluate import _traj_summary

    def row(gt_pt: float, our_pt: float, gt_rot: float, our_rot: float) -> dict:
        side = {"step_m": 0.0}
        return {
            "traj_product": {
                "gt": {**side, "point_m": gt_pt, "rotation_rad": gt_rot},
                "ours": {**side, "point_m": our_pt, "rotation_rad": our_rot},
            }
        }

    # the points within 20 % on both episodes, the rotation angle on the first only
    s = _traj_summary([row(1e-3, 1.1e-3, 2e-3, 2.2e-3), row(1e-3, 0.9e-3, 2e-3, 5e-3)])
    assert s["traj_product_ours_within_20pct"] == "2/2"
    assert s["traj_product_ours_rotation_within_20pct"] == "1/2"
    assert "traj_every_ours_within_20pct" not in s
