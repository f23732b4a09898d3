"""Demonstration sequences and live views of the procedural scene, with their ground truth."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.mixing import so3_exp
from ditto_core.recording import MaskKind, Recording, TimeSteps
from ditto_core.synthetic.config import (
    _ID_HAND,
    _ID_OBJECT,
    _ID_SECONDARY,
    _ID_TABLE,
    LiveScene,
    Shape,
    SyntheticConfig,
    SyntheticSequence,
    look_at,
    pose,
)
from ditto_core.synthetic.raycast import _Body, _render


def _resting_pose(shape: Shape, xy: tuple[float, float], yaw: float) -> np.ndarray:
    return pose(so3_exp(np.array([0.0, 0.0, yaw])), (xy[0], xy[1], shape.size[2] / 2))


def _smooth(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3 - 2 * s)


def _object_pose(cfg: SyntheticConfig, i: int) -> np.ndarray:
    P0 = _resting_pose(cfg.object, cfg.object_xy, cfg.object_yaw)
    s = _smooth((i - cfg.t_start) / max(1, cfg.t_stop - cfg.t_start))
    R = so3_exp(s * np.asarray(cfg.motion_rotation)) @ P0[:3, :3]  # rotation about the body centre (world axes)
    return pose(R, P0[:3, 3] + s * np.asarray(cfg.motion_translation))


def _hand_pose(cfg: SyntheticConfig, i: int, T_world_body: np.ndarray) -> np.ndarray | None:
    """The hand covers part of the object's camera-facing side; it approaches two frames before t_start and holds
    the object from t_start to t_stop: the grasp of t_start, fixed in the body frame, turned about the body's z axis
    by ``hand_slip`` rad per frame (0: rigidly)."""
    if not cfg.hand or i < cfg.t_start - 2 or i > cfg.t_stop + 2:
        return None
    if cfg.t_start < i <= cfg.t_stop:
        T_grasp = _object_pose(cfg, cfg.t_start)
        held = _hand_pose(cfg, cfg.t_start, T_grasp)
        assert held is not None
        slip = pose(so3_exp(np.array([0.0, 0.0, cfg.hand_slip * (i - cfg.t_start)])), (0.0, 0.0, 0.0))
        return T_world_body @ slip @ np.linalg.inv(T_grasp) @ held
    half = np.asarray(cfg.object.size) / 2
    T_body_world = np.linalg.inv(T_world_body)
    cam_w = (
        -look_at(np.asarray(cfg.camera_eye), np.asarray(cfg.camera_target))[:3, :3].T
        @ look_at(np.asarray(cfg.camera_eye), np.asarray(cfg.camera_target))[:3, 3]
    )
    to_cam = T_body_world[:3, :3] @ (cam_w - T_world_body[:3, 3])  # camera direction in the body frame
    to_cam[2] = 0.0
    to_cam /= max(np.linalg.norm(to_cam), 1e-9)
    side = np.array([-to_cam[1], to_cam[0], 0.0])
    # palm on the camera-facing side, shifted sideways so that about a third of the object stays hidden
    offset = to_cam * (max(half[0], half[1]) + 0.012) + side * (0.6 * half[0]) + np.array([0.0, 0.0, 0.01])
    if i < cfg.t_start:  # approaching
        offset = offset + side * 0.03 * (cfg.t_start - i) + np.array([0.0, 0.0, 0.02])
    elif i > cfg.t_stop:  # leaving
        offset = offset + side * 0.03 * (i - cfg.t_stop) + np.array([0.0, 0.0, 0.02])
    R = np.stack([side, to_cam, np.array([0.0, 0.0, 1.0])], axis=1)  # palm thin along to_cam
    return T_world_body @ pose(R, offset)


def _bodies(
    cfg: SyntheticConfig, T_obj: np.ndarray, T_sec: np.ndarray | None, T_hand: np.ndarray | None
) -> list[_Body]:
    bodies = [
        _Body(
            _ID_TABLE,
            np.eye(4),
            "plane",
            texture_seed=cfg.seed + 101,
            tint=(0.75, 0.65, 0.5),
            cells=(0.03, 0.01, 0.004),
        ),
        _Body(
            _ID_OBJECT, T_obj, cfg.object.kind, np.asarray(cfg.object.size), cfg.object.texture_seed, cfg.object.tint
        ),
    ]
    if cfg.secondary is not None and T_sec is not None:
        s = cfg.secondary
        bodies.append(_Body(_ID_SECONDARY, T_sec, s.kind, np.asarray(s.size), s.texture_seed, s.tint))
    if T_hand is not None:
        bodies.append(
            _Body(_ID_HAND, T_hand, "ellipsoid", np.array([0.04, 0.018, 0.045]), 55, (0.85, 0.62, 0.5), (0.02, 0.008))
        )
    return bodies


def _intrinsics(cfg: SyntheticConfig) -> Intrinsics:
    return Intrinsics(cfg.fx, cfg.fy, (cfg.width - 1) / 2, (cfg.height - 1) / 2, cfg.width, cfg.height)


def _lazy_recording(
    render: Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray]],
    n: int,
    K: Intrinsics,
    ts: TimeSteps,
    source: str,
) -> Recording:
    cached = lru_cache(maxsize=64)(render)
    ids_of = {MaskKind.OBJECT: _ID_OBJECT, MaskKind.SECONDARY: _ID_SECONDARY, MaskKind.HAND: _ID_HAND}

    def mask(kind: MaskKind, i: int) -> np.ndarray | None:
        m = cached(i)[2] == ids_of[MaskKind(kind)]
        return m if m.any() else None

    return Recording(
        intrinsics=K,
        num_frames=n,
        time_steps=ts,
        load_rgb=lambda i: cached(i)[0].copy(),
        load_depth=lambda i: cached(i)[1].copy(),
        load_mask=mask,
        source=source,
        layout="arrays",
    )


def make_sequence(config: SyntheticConfig | None = None) -> SyntheticSequence:
    """A lazily rendered demonstration: object moved between ``t_start`` and ``t_stop`` (frame 0 hand-free)."""
    cfg = config or SyntheticConfig()
    K = _intrinsics(cfg)
    T_cam_world = look_at(np.asarray(cfg.camera_eye), np.asarray(cfg.camera_target))
    T_sec = _resting_pose(cfg.secondary, cfg.secondary_xy, 0.0) if cfg.secondary is not None else None
    T_obj = np.stack([_object_pose(cfg, i) for i in range(cfg.num_frames)])

    def render(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng([cfg.seed, i])
        return _render(_bodies(cfg, T_obj[i], T_sec, _hand_pose(cfg, i, T_obj[i])), K, T_cam_world, rng, cfg)

    rec = _lazy_recording(render, cfg.num_frames, K, TimeSteps(cfg.t_start, cfg.t_stop), f"<synthetic seed={cfg.seed}>")
    return SyntheticSequence(
        recording=rec,
        T_cam_body=np.einsum("ij,njk->nik", T_cam_world, T_obj),
        T_cam_secondary=None if T_sec is None else T_cam_world @ T_sec,
        T_cam_world=T_cam_world,
        config=cfg,
    )


def make_live_scene(
    sequence: SyntheticSequence,
    *,
    object_shift: tuple[float, float] = (0.05, -0.04),
    object_yaw: float = 0.5,
    secondary_shift: tuple[float, float] = (-0.02, 0.04),
    secondary_yaw: float = 0.0,
    seed: int = 1,
) -> LiveScene:
    """One live frame: the objects of ``sequence`` at new table poses (shift in metres, yaw in radians, about
    their own vertical axes), seen by the same camera, no hand; with the true demo->live transforms."""
    cfg = sequence.config
    K = _intrinsics(cfg)
    T_cw = sequence.T_cam_world
    P0 = _object_pose(cfg, 0)
    T_obj = pose(so3_exp(np.array([0.0, 0.0, object_yaw])) @ P0[:3, :3], P0[:3, 3] + np.array([*object_shift, 0.0]))
    T_sec = None
    if cfg.secondary is not None:
        S0 = _resting_pose(cfg.secondary, cfg.secondary_xy, 0.0)
        T_sec = pose(
            so3_exp(np.array([0.0, 0.0, secondary_yaw])) @ S0[:3, :3], S0[:3, 3] + np.array([*secondary_shift, 0.0])
        )

    def render(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng([cfg.seed, 1000 + seed])
        return _render(_bodies(cfg, T_obj, T_sec, None), K, T_cw, rng, cfg)

    rec = _lazy_recording(render, 1, K, TimeSteps(), f"<synthetic live seed={seed}>")
    T_live_demo_object = (T_cw @ T_obj) @ np.linalg.inv(T_cw @ P0)
    T_live_demo_secondary = None
    if T_sec is not None and sequence.T_cam_secondary is not None:
        T_live_demo_secondary = (T_cw @ T_sec) @ np.linalg.inv(sequence.T_cam_secondary)
    return LiveScene(
        recording=rec,
        T_live_demo_object=T_live_demo_object,
        T_live_demo_secondary=T_live_demo_secondary,
        T_cam_body=T_cw @ T_obj,
        T_cam_secondary=None if T_sec is None else T_cw @ T_sec,
    )
