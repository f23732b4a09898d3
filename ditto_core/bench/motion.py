"""Demonstration motions of the ten tasks: where the object and the hand are at every frame.

A demonstration is played back kinematically: the hand enters from out of view, reaches a pre-grasp and
the grasp pose, holds still while "closing", carries the object along the task's waypoints (the object is
rigidly attached to the hand), releases and retracts. Waypoints, heights, timing and the final placement
are randomised per demonstration (a human never repeats a movement exactly).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ditto_core.bench.hand import HandShape
from ditto_core.scenes._se3 import inv, rot_z
from ditto_core.scenes.spec import ObjectSpec, SceneSpec

__all__ = ["DemoMotion", "plan_demo"]

HIDDEN = np.array([0.0, -3.0, 3.0])  # hand parking spot behind the camera (out of view)


@dataclass(frozen=True)
class DemoMotion:
    """Per-frame world poses of one demonstration (N frames).

    Attributes:
        T_world_object: (N, 4, 4) manipulated body pose (articulated: the moving body).
        T_world_hand: (N, 4, 4) hand frame pose (see :mod:`ditto_core.bench.hand`).
        joint_value: (N,) articulation joint values, or None.
        t_grasp: first frame where the hand holds the object (``time_steps.yaml`` ``t_start``).
        t_release: last frame where the hand holds the object (``t_stop``).
        hand_shape: grip geometry of the hand.
        hand_visible: (N,) bool, False while the hand is parked out of view.
    """

    T_world_object: np.ndarray
    T_world_hand: np.ndarray
    joint_value: np.ndarray | None
    t_grasp: int
    t_release: int
    hand_shape: HandShape
    hand_visible: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.T_world_object.shape[0])


def _T(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _cruise(s: np.ndarray, ramp: float = 0.25) -> np.ndarray:
    """Progress with smooth (cosine) acceleration over ``ramp`` at both ends and constant speed between: the
    peak speed is 1 / (1 - ramp) of the mean (min-jerk: 1.875), so the steps between sampled frames stay
    near the paper's ~5 cm / 0.15 rad."""
    s = np.clip(s, 0.0, 1.0)
    v_max = 1.0 / (1.0 - ramp)
    out = np.empty_like(s)
    a = s < ramp
    b = s > 1 - ramp
    m = ~(a | b)
    # distance covered during a ramp: v_max * ramp / 2
    out[a] = v_max * (s[a] / 2 - ramp / (2 * np.pi) * np.sin(np.pi * s[a] / ramp))
    out[m] = v_max * (ramp / 2 + (s[m] - ramp))
    sb = 1 - s[b]
    out[b] = 1 - v_max * (sb / 2 - ramp / (2 * np.pi) * np.sin(np.pi * sb / ramp))
    return out


def _path(keys: list[np.ndarray], fractions: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Poses along piecewise-linear/slerp segments between ``keys``; ``fractions`` (len(keys)-1) sum to 1,
    ``s`` (n,) in [0, 1] the global progress. Returns (n, 4, 4)."""
    edges = np.concatenate([[0.0], np.cumsum(fractions)])
    edges[-1] = 1.0
    out = np.zeros((len(s), 4, 4))
    for i, si in enumerate(s):
        k = int(np.clip(np.searchsorted(edges, si, side="right") - 1, 0, len(keys) - 2))
        u = (si - edges[k]) / max(edges[k + 1] - edges[k], 1e-9)
        u = float(np.clip(u, 0, 1))
        A, B = keys[k], keys[k + 1]
        rots = Rotation.from_matrix(np.stack([A[:3, :3], B[:3, :3]]))
        R = Slerp([0.0, 1.0], rots)([u]).as_matrix()[0]
        out[i] = _T(R, (1 - u) * A[:3, 3] + u * B[:3, 3])
    return out


def _frame(z: np.ndarray, x_hint: np.ndarray) -> np.ndarray:
    """Rotation with columns (x, y, z): z = approach, x = ``x_hint`` orthogonalised, y = z × x."""
    z = z / np.linalg.norm(z)
    x = x_hint - z * (x_hint @ z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _toward_camera(v: np.ndarray) -> np.ndarray:
    """Flip a horizontal direction so it points towards the camera side (-y)."""
    return -v if v[1] > 0 else v


def _grasp(spec: SceneSpec, T_wo: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, HandShape]:
    """The hand pose in the world at the grasp, and the grip geometry, for the task's object."""
    task = spec.task
    R0, p0 = T_wo[:3, :3], T_wo[:3, 3]
    down = np.array([0.0, 0.0, -1.0])
    tocam = np.array([0.0, -1.0, 0.0])
    jitter = rng.normal(scale=0.08, size=3)
    if task in ("coke_tray", "pour_cup"):
        r = 0.033 if task == "coke_tray" else 0.04
        Rh = _frame(np.array([-1.0, 0.15, -0.2]) + jitter, tocam)
        return _T(Rh, p0 + np.array([0, 0, 0.012])), HandShape(r, r, 0.7 * r)
    if task == "tennisball":
        Rh = _frame(np.array([-0.6, 0.2, -0.8]) + jitter, tocam)
        return _T(Rh, p0), HandShape(0.033, 0.033, 0.024)
    if task == "plug_charger":
        # a small object: grasped from its right side like the can (a top grasp hides all of it from this camera)
        ax = [R0[:, 0], R0[:, 1]]
        k = int(np.argmax([abs(a[1]) for a in ax]))  # the body axis closest to the camera direction
        half = (0.022, 0.03)
        Rh = _frame(np.array([-1.0, 0.15, -0.35]) + jitter, tocam)
        return _T(Rh, p0 + np.array([0, 0, 0.004])), HandShape(half[k], half[1 - k], 0.6 * half[k])
    if task in ("sponge_tray", "cleanup_box"):
        # grip across the body axis that faces the camera
        ax = [R0[:, 0], R0[:, 1]]
        k = int(np.argmax([abs(a[1]) for a in ax]))
        half = {"sponge_tray": (0.047, 0.032), "cleanup_box": (0.05, 0.038)}[task]
        hh = {"sponge_tray": 0.018, "cleanup_box": 0.032}[task]
        Rh = _frame(down + np.array([0, 0.25, 0]) + jitter, _toward_camera(ax[k]))
        return _T(Rh, p0 + np.array([0, 0, 0.004])), HandShape(half[k], hh, 0.5 * hh)
    if task == "paperroll":
        axis = R0[:, 2]
        x = _toward_camera(np.cross(np.array([0, 0, 1.0]), axis))
        Rh = _frame(down + jitter, x)
        r = spec.manipulated.parts[0].size[0]  # the roll's radius
        return _T(Rh, p0 + 0.02 * axis), HandShape(r, r, 0.02)
    if task == "hanoi_ring":
        radial = rot_z(np.deg2rad(rng.uniform(-30, 30))) @ np.array([1.0, 0.0, 0.0])
        Rh = _frame(down + jitter, radial)
        return _T(Rh, p0 + 0.034 * radial), HandShape(0.012, 0.01, 0.008)
    obj = spec.manipulated
    handle = obj.part("handle")
    h_world = T_wo @ np.append(handle.pos, 1.0)
    into = R0 @ np.array([0.0, 1.0, 0.0])  # the handle is on the body's -y side; approach along +y
    if task == "drawer_open":
        Rh = _frame(into + jitter * 0.5, np.array([0.0, 0.0, -1.0]))
    else:  # cabinet_open: vertical bar, fingers around the hinge side
        Rh = _frame(into + jitter * 0.5, -(R0 @ np.array([1.0, 0.0, 0.0])))
    return _T(Rh, h_world[:3]), HandShape(0.008, 0.008, 0.006)


def _goal_pose(spec: SceneSpec, T_wo: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """World pose where the object is put down (place / insertion tasks), with a per-demo jitter."""
    sec = spec.secondary
    assert sec is not None and spec.goal.T_secondary_object is not None
    T_ws = sec.T_world_body
    T_so = np.asarray(spec.goal.T_secondary_object)
    rel = inv(T_ws) @ T_wo
    yaw_now = np.arctan2(rel[1, 0], rel[0, 0])
    if spec.task in ("coke_tray", "tennisball", "hanoi_ring"):
        yaw = yaw_now + rng.uniform(-0.3, 0.3)  # rotationally symmetric: little re-orientation
    else:
        step = np.pi / 2 if spec.task in ("sponge_tray", "cleanup_box") else np.pi
        yaw = np.round(yaw_now / step) * step + rng.normal(scale=0.05)
    jit = np.array([rng.normal(scale=0.008), rng.normal(scale=0.008), 0.0])
    if spec.task == "plug_charger":
        jit[:] = 0.0
    return T_ws @ _T(rot_z(yaw), T_so[:3, 3] + jit)


def _keys(spec: SceneSpec, T0: np.ndarray, rng: np.random.Generator) -> tuple[list[np.ndarray], np.ndarray]:
    """Carry waypoints (world poses of the object) and segment fractions."""
    up = np.array([0.0, 0.0, 1.0])
    task = spec.task
    lift = rng.uniform(0.04, 0.08)
    if task == "paperroll":
        axis = T0[:3, 2]
        R_min = Rotation.align_vectors([up], [axis])[0].as_matrix()
        R_up = R_min @ T0[:3, :3]
        shift = rng.uniform(-0.05, 0.05, size=2) + np.array([0.05, 0.03])
        half_length = spec.manipulated.parts[0].size[1]  # standing on its end
        p_end = np.array([T0[0, 3] + shift[0], T0[1, 3] + shift[1], half_length])
        mid = _T(Rotation.from_matrix(np.stack([T0[:3, :3], R_up])).mean().as_matrix(), T0[:3, 3] + up * (lift + 0.04))
        above = _T(R_up, p_end + up * rng.uniform(0.02, 0.04))
        return [T0, mid, above, _T(R_up, p_end)], _fractions(rng, [0.3, 0.45, 0.25])
    if task == "pour_cup":
        sec = spec.secondary
        assert sec is not None
        c = sec.T_world_body[:3, 3]
        u = c[:2] - T0[:2, 3]
        u = np.append(u / np.linalg.norm(u), 0.0)
        pour_at = c - u * rng.uniform(0.05, 0.08) + up * rng.uniform(0.15, 0.19)
        K1 = _T(T0[:3, :3], T0[:3, 3] + up * lift)
        K2 = _T(T0[:3, :3], pour_at)
        tilt = rng.uniform(1.45, 1.85)
        Rt = Rotation.from_rotvec(np.cross(up, u) * tilt).as_matrix() @ T0[:3, :3]
        return [T0, K1, K2, _T(Rt, pour_at + up * 0.01)], _fractions(rng, [0.2, 0.4, 0.4])
    G = _goal_pose(spec, T0, rng)
    if task == "hanoi_ring":
        h_above = 0.2 + rng.uniform(0.0, 0.02)  # above the peg's top at 0.14 m
        K1 = _T(T0[:3, :3], T0[:3, 3] + up * (h_above - T0[2, 3]) * 0.6)
        K2 = _T(G[:3, :3], np.append(G[:2, 3], h_above))
        return [T0, K1, K2, G], _fractions(rng, [0.25, 0.4, 0.35])
    if task == "tennisball":
        drop = G.copy()
        drop[2, 3] = 0.115 + rng.uniform(0.0, 0.02)  # released above the rim, then it falls in
        K1 = _T(T0[:3, :3], T0[:3, 3] + up * lift)
        return [T0, K1, drop], _fractions(rng, [0.35, 0.65])
    hover = rng.uniform(0.03, 0.06) if task != "plug_charger" else rng.uniform(0.04, 0.06)
    # a hand carries the object over the container's rim, not through it: both carry waypoints keep the
    # object's bottom 2 cm above the secondary object's top (the storage box's 7 cm walls; trays are lower)
    clear = _over_rim_height(spec) + 0.02
    K1 = _T(T0[:3, :3], np.append(T0[:2, 3], max(T0[2, 3] + lift, clear)))
    K2 = _T(G[:3, :3], np.append(G[:2, 3], max(G[2, 3] + hover, clear)))
    return [T0, K1, K2, G], _fractions(rng, [0.25, 0.5, 0.25])


def _over_rim_height(spec: SceneSpec) -> float:
    """World height (m) of the manipulated body's origin at which its lowest point is level with the
    secondary object's highest point (0 without a secondary object)."""
    if spec.secondary is None:
        return 0.0
    sec_pts = spec.secondary.T_world_body[:3, :3] @ spec.secondary.surface_points(400).T
    top = float(spec.secondary.T_world_body[2, 3] + sec_pts[2].max())
    obj = spec.manipulated
    below = float(-(obj.T_world_body[:3, :3] @ obj.surface_points(400).T)[2].min())
    return top + below


def _fractions(rng: np.random.Generator, base: list[float]) -> np.ndarray:
    f = np.asarray(base) * rng.uniform(0.8, 1.2, size=len(base))
    return f / f.sum()


def plan_demo(spec: SceneSpec, rng: np.random.Generator) -> DemoMotion:
    """The per-frame poses of one demonstration of ``spec`` (40-70 frames)."""
    obj: ObjectSpec = spec.manipulated
    T0 = obj.T_world_body
    n_idle, n_app, n_hold = int(rng.integers(1, 3)), int(rng.integers(10, 15)), 2
    n_carry, n_ret = int(rng.integers(24, 35)), int(rng.integers(5, 9))
    T_wh_grasp, shape = _grasp(spec, T0, rng)
    T_oh = inv(T0) @ T_wh_grasp

    joint: np.ndarray | None = None
    if obj.articulation is not None:
        art = obj.articulation
        q_end = spec.goal.value * rng.uniform(1.0, 1.35)
        q_end = float(np.clip(q_end, art.range[0], art.range[1]))
        qs = q_end * _cruise(np.linspace(0, 1, n_carry))
        carry = np.stack([pose_at(obj, q) for q in qs])
        joint = np.concatenate([np.zeros(1 + n_idle + n_app + n_hold), qs, np.full(n_ret, qs[-1])])
    else:
        keys, fr = _keys(spec, T0, rng)
        carry = _path(keys, fr, _cruise(np.linspace(0, 1, n_carry)))

    # approach: enter from up/behind along the forearm, pre-grasp 8 cm back along the approach, grasp
    Rg, pg = T_wh_grasp[:3, :3], T_wh_grasp[:3, 3]
    arm = Rg @ np.array([-0.88, 0.0, -0.47])
    start = _T(Rg, pg + 0.45 * arm + np.array([0.0, 0.0, 0.15]))
    pre = _T(Rg, pg - 0.08 * Rg[:, 2] + np.array([0.0, 0.0, 0.02]))
    approach = _path([start, pre, T_wh_grasp], _fractions(rng, [0.6, 0.4]), _min_jerk(np.linspace(0, 1, n_app)))

    T_wo_list: list[np.ndarray] = [T0] * (1 + n_idle + n_app + n_hold)
    T_wh_list: list[np.ndarray] = [_T(np.eye(3), HIDDEN)] * (1 + n_idle) + list(approach) + [T_wh_grasp] * n_hold
    t_grasp = 1 + n_idle + n_app - 1
    T_wo_list += list(carry)
    T_wh_list += [c @ T_oh for c in carry]
    t_release = len(T_wo_list) - 1
    last = carry[-1]
    if spec.task == "pour_cup":  # the mug is held tilted over the bowl: no release in the air
        T_wo_list += [last] * n_ret
        T_wh_list += [last @ T_oh] * n_ret
    else:
        Th = last @ T_oh
        away = _T(Th[:3, :3], Th[:3, 3] - 0.1 * Th[:3, 2] + np.array([0, 0, 0.15]))
        T_wh_list += list(_path([Th, away], np.array([1.0]), _min_jerk(np.linspace(0, 1, n_ret + 1)[1:])))
        if spec.task == "tennisball":
            g = _goal_pose(spec, T0, np.random.default_rng(0)).copy()
            g[:2, 3] = last[:2, 3]
            g[:3, :3] = last[:3, :3]
            fall = np.clip((np.arange(1, n_ret + 1) / 2.5) ** 2, 0, 1)
            T_wo_list += [_T(last[:3, :3], (1 - f) * last[:3, 3] + f * g[:3, 3]) for f in fall]
        else:
            T_wo_list += [last] * n_ret
    visible = np.array([not np.allclose(T[:3, 3], HIDDEN) for T in T_wh_list])
    return DemoMotion(
        T_world_object=np.stack(T_wo_list),
        T_world_hand=np.stack(T_wh_list),
        joint_value=joint,
        t_grasp=t_grasp,
        t_release=t_release,
        hand_shape=shape,
        hand_visible=visible,
    )


def pose_at(obj: ObjectSpec, q: float) -> np.ndarray:
    """(4, 4) world pose of an articulated body at joint value ``q``."""
    from ditto_core.scenes._se3 import pose

    assert obj.articulation is not None
    return pose(obj.pos, obj.quat_wxyz) @ obj.articulation.T_body0_body(q)
