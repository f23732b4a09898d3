"""Generalisation failures of session 7: a part slowing below the fit threshold, static scenery under a drifted
track, hand-coloured object pixels far from the hand, a static secondary whose track drifted."""

from __future__ import annotations

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.recording import Recording, TimeSteps
from ditto_core.segment.colors import ColorModel
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.frame_masks import FrameMasker, Scene
from ditto_core.segment.propagate import PropagateConfig, split_static
from ditto_core.segment.secondary import pick_secondary
from ditto_core.segment.tabletop import Plane, plane_heights
from ditto_core.segment.track import Track, make_track


def _correspondences(
    n_static: int, n_moving: int, step: np.ndarray, noise: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) (N, 3) metres: a static carcass and a part translated by ``step`` (3,), both with ``noise`` (m)."""
    rng = np.random.default_rng(seed)
    A = np.concatenate(
        [
            rng.uniform([-0.2, -0.1, 0.6], [0.2, 0.1, 0.8], (n_static, 3)),
            rng.uniform([-0.1, 0.0, 0.55], [0.1, 0.1, 0.6], (n_moving, 3)),
        ]
    )
    B = A.copy()
    B[n_static:] += step
    return A, B + noise * rng.standard_normal(A.shape)


def test_a_part_slowing_below_the_fit_threshold_still_splits_from_its_carcass() -> None:
    cfg = PropagateConfig()
    step = np.array([0.0, 0.0045, -0.0015])  # 4.7 mm per frame: below the 6 mm fit threshold
    A, B = _correspondences(600, 350, step, noise=0.0006)
    moving = split_static(A, B, cfg, np.random.default_rng(0), slowing=True)
    assert moving is not None and moving.ok
    # the part's own step, not a compromise between it and the static carcass (about half of it)
    assert np.linalg.norm(moving.T[:3, 3] - step) < 0.001
    assert moving.inliers >= 300
    # a part starting from rest is not split this way (its first small steps hold the hand's pixels too)
    assert split_static(A, B, cfg, np.random.default_rng(0)) is None


def test_a_slowly_turning_rigid_object_is_not_split() -> None:
    # one rigid rotation (its far edge moves 4 mm) whose points near the axis barely move: the static-looking
    # ones agree with the moving ones' step too, so it is one object (fitted on all its correspondences)
    rng = np.random.default_rng(1)
    A = rng.uniform([-0.06, -0.06, 0.6], [0.06, 0.06, 0.66], (900, 3))
    a = np.deg2rad(2.0)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    c = np.array([-0.06, 0.0, 0.63])  # the axis along one edge: the near edge does not move
    B = (A - c) @ R.T + c + 0.0006 * rng.standard_normal(A.shape)
    assert split_static(A, B, PropagateConfig(), np.random.default_rng(0), slowing=True) is None


def test_two_parts_both_still_are_not_split() -> None:
    A, B = _correspondences(600, 350, np.zeros(3), noise=0.0006)
    assert split_static(A, B, PropagateConfig(), np.random.default_rng(0), slowing=True) is None


K_DOWN = Intrinsics(100.0, 100.0, 39.5, 29.5, 80, 60)  # looking straight down: 1 px ~ 1 cm at 1 m
FLOOR = Plane(normal=np.array([0.0, 0.0, -1.0]), offset=1.0, inlier_ratio=1.0)  # z = 1 m, normal to the camera


def _slab_frames(cols: list[tuple[int, int]], top: float = 0.97) -> tuple[np.ndarray, np.ndarray]:
    """rgb (N, 60, 80, 3) and depth (N, 60, 80): a floor at 1 m and a slab (rows 20-39, top at ``top`` m) at
    columns ``cols[i]`` in frame i."""
    n = len(cols)
    rgb = np.full((n, 60, 80, 3), (90, 90, 200), np.uint8)
    depth = np.ones((n, 60, 80), np.float32)
    for i, (c0, c1) in enumerate(cols):
        rgb[i, 20:40, c0:c1] = (230, 200, 40)
        depth[i, 20:40, c0:c1] = top
    return rgb, depth


def _masker(
    rgb: np.ndarray,
    depth: np.ndarray,
    obj: Track,
    secondary: Track | None = None,
    hand: dict[int, np.ndarray] | None = None,
    hand_colors: ColorModel | None = None,
) -> FrameMasker:
    rec = Recording.from_arrays(rgb, depth, K_DOWN)
    none = np.zeros(depth.shape[1:], bool)
    scene = Scene(
        recording=rec,
        plane=FLOOR,
        heights0=plane_heights(depth[0], K_DOWN, FLOOR),
        heights={},
        hand_mask=lambda t: (hand or {}).get(t, none),
        hand_colors=hand_colors or ColorModel(),
        background_colors=ColorModel(),
        time_steps=TimeSteps(),
    )
    return FrameMasker(scene, obj, secondary, None, SegmentConfig(), np.random.default_rng(0))


def _slab_track(rgb0: np.ndarray, depth0: np.ndarray, mask0: np.ndarray, shift_px: float) -> Track:
    tr = make_track(mask0, rgb0, depth0, K_DOWN, "auto", np.random.default_rng(0), SegmentConfig())
    assert tr is not None
    T = np.eye(4)
    T[0, 3] = shift_px * 0.97 / K_DOWN.fx  # metres at the slab's top
    tr.poses = [np.eye(4), T]
    return tr


def test_a_drifted_track_does_not_take_the_static_floor_beside_the_object() -> None:
    # the slab moved 35 px; its track overshoots by 8 px: the rendered top (3 cm above the floor) lies within the
    # depth tolerance of the floor there, which shows the same depth as in frame 0
    rgb, depth = _slab_frames([(10, 26), (45, 61)])
    mask0 = depth[0] < 0.99
    masker = _masker(rgb, depth, _slab_track(rgb[0], depth[0], mask0, 35 + 8))
    masker.frame(0)
    om = masker.frame(1).object
    truth = depth[1] < 0.99
    assert not (om & ~truth).any()  # none of the floor beyond the slab
    assert (om & truth).sum() >= 0.8 * truth.sum()  # the slab itself, grown back from the overlapping part


def test_hand_coloured_pixels_on_the_tracked_surface_far_from_the_hand_stay_object() -> None:
    # a dark handle on the slab has the sleeve's colours: vetoed next to the hand (a finger may be there), kept on
    # the rendered surface far from any hand (drawer_open seed-11 demo_1: the drawer's handle before the grasp);
    # skin there is a finger the hand mask missed
    rgb, depth = _slab_frames([(10, 26), (45, 61), (45, 61)])
    rgb[:, 27:33, 14:22] = (40, 40, 60)
    rgb[1:, 27:33, 49:57] = (40, 40, 60)
    rgb[1, 20:23, 56:61] = (222, 173, 143)  # and a finger the hand mask missed (skin-coloured): still vetoed
    sleeve = np.zeros((60, 80), bool)
    sleeve[0:10, 0:80] = True
    hand_colors = ColorModel()
    hand_colors.add(np.full((60, 80, 3), (40, 40, 60), np.uint8), sleeve)
    hand_colors.add(np.full((60, 80, 3), (222, 173, 143), np.uint8), sleeve)
    mask0 = depth[0] < 0.99
    tr = _slab_track(rgb[0], depth[0], mask0, 35)
    tr.poses.append(tr.poses[1])
    hand2 = np.zeros((60, 80), bool)
    hand2[24:36, 57:66] = True  # a hand over the slab's edge next to the handle in frame 2
    rgb[2, 24:36, 61:66] = (222, 173, 143)
    masker = _masker(rgb, depth, tr, hand={2: hand2}, hand_colors=hand_colors)
    masker.frame(0)
    handle = np.zeros((60, 80), bool)
    handle[27:33, 49:57] = True
    m1 = masker.frame(1).object
    assert m1[handle].all()
    assert not m1[20:23, 56:61].any()
    assert not masker.frame(2).object[handle].any()


def test_a_static_secondary_keeps_its_frame_0_pose_when_its_track_drifted() -> None:
    # the tray did not move (its surface still shows frame 0's depth at the last step), but its track took steps
    # from the flow of the hand and object over it (hanoi_ring seed-23 demo_1: the peg's track 37 mm off): it is
    # static scenery, so its masks come from its frame-0 pose
    rgb, depth = _slab_frames([(5, 20), (36, 48)])
    rgb[:, 15:45, 50:75] = (60, 170, 60)
    depth[:, 15:45, 50:75] = 0.96
    rng = np.random.default_rng(0)
    cfg = SegmentConfig()
    obj = make_track(depth[0] < 0.975, rgb[0], depth[0], K_DOWN, "auto", rng, cfg)
    tray = make_track(depth[0] < 0.965, rgb[0], depth[0], K_DOWN, "auto", rng, cfg)
    assert obj is not None and tray is not None
    T = np.eye(4)
    T[0, 3] = 31 * 0.97 / K_DOWN.fx
    obj.poses = [np.eye(4), T]
    drift = np.eye(4)
    drift[1, 3] = 0.04
    tray.poses = [np.eye(4), drift]
    rec = Recording.from_arrays(rgb, depth, K_DOWN)
    warnings: list[str] = []
    pick = pick_secondary(rec, [obj, tray], 0, 1, np.zeros((60, 80), bool), FLOOR, cfg, rng, warnings)
    assert pick.index == 1, warnings
    assert np.allclose(tray.poses[1], np.eye(4))
