"""From a warped object trajectory and a grasp to a timed joint trajectory (paper Sec. III-C).

With a stable grasp the hand moves rigidly with the object, so the end-effector poses are

    T_base_ee(t) = T_base_cam @ T_cam_object(t) @ T_object_ee,   T_object_ee = T_cam_object(0)^-1 @ T_cam_ee_grasp

(``T_cam_object`` from the WARPED document, live camera frame). The poses between the sparse warped
steps are interpolated on SE(3) (linear position, slerp rotation) so consecutive waypoints are close
and IK can follow them continuously; :mod:`ditto_core.robot.timing` times the joint paths.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ditto_core.errors import IKFailed
from ditto_core.robot.timing import TimedPath, concat, time_parameterize

__all__ = [
    "ee_path_from_object_path",
    "interpolate_poses",
    "offset_along_approach",
    "PlanConfig",
    "MotionPlan",
    "plan_motion",
]


def ee_path_from_object_path(T_base_cam: np.ndarray, T_cam_object: np.ndarray, T_object_ee: np.ndarray) -> np.ndarray:
    """(T, 4, 4) ``T_base_ee(t) = T_base_cam @ T_cam_object(t) @ T_object_ee`` for (T, 4, 4) object poses."""
    return np.einsum("ij,tjk,kl->til", np.asarray(T_base_cam), np.asarray(T_cam_object), np.asarray(T_object_ee))


def interpolate_poses(T: np.ndarray, *, max_step: float = 0.01, max_angle: float = 0.05) -> np.ndarray:
    """Densify (N, 4, 4) poses: between consecutive poses insert points so that no step moves more than
    ``max_step`` metres or rotates more than ``max_angle`` radians. Returns (M, 4, 4), M >= N, including
    every input pose."""
    T = np.asarray(T, dtype=np.float64).reshape(-1, 4, 4)
    out = [T[0]]
    for a, b in zip(T[:-1], T[1:], strict=True):
        d = float(np.linalg.norm(b[:3, 3] - a[:3, 3]))
        ang = float(np.linalg.norm(Rotation.from_matrix(b[:3, :3] @ a[:3, :3].T).as_rotvec()))
        n = max(1, int(np.ceil(max(d / max_step, ang / max_angle))))
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([a[:3, :3], b[:3, :3]])))
        for s in np.arange(1, n + 1) / n:
            M = np.eye(4)
            M[:3, :3] = slerp([s]).as_matrix()[0]
            M[:3, 3] = (1 - s) * a[:3, 3] + s * b[:3, 3]
            out.append(M)
    return np.stack(out)


def offset_along_approach(T_base_ee: np.ndarray, distance: float) -> np.ndarray:
    """The pose moved ``distance`` metres back along its own approach axis (-z of the tool frame)."""
    T = np.array(T_base_ee, dtype=np.float64)
    T[:3, 3] -= distance * T[:3, 2]
    return T


# ---------------------------------------------------------------------------------------------
# grasp selection by reachability and the full motion plan


@dataclass(frozen=True)
class PlanConfig:
    pregrasp_distance: float = 0.10  # metres back along the approach before the straight grasp move
    retreat_distance: float = 0.10  # metres back along the approach after release
    max_step: float = 0.01  # metres between Cartesian waypoints
    max_angle: float = 0.05  # radians between Cartesian waypoints
    free_speed: float = 0.8  # fraction of the joint velocity/acceleration limits for free motion
    contact_speed: float = 0.2  # ... for the grasp approach, the follow and the retreat
    max_grasps_tried: int = 60  # ranked grasps checked for reachability before giving up
    time_budget: float = 3.0  # seconds of IK for the reachability filter
    posture_seeds: int = 4  # pre-grasp IK seeds per hand orientation (redundant elbow / wrist postures)
    good_margin: float = 0.15  # radians of joint-limit margin along the whole path that ends the search
    lift_height: float = 0.03  # metres: a pick-up rises straight this high before the path moves sideways
    palm_clearance: float = 0.003  # metres: obstacle points this close to the palm along the path reject it
    # release early: when the palm would meet an obstacle only at the end of a straight descent onto the goal
    # (a ring lowered down a peg taller than the fingers), the hand lets go above the goal and the object
    # drops the rest of the way, at most this far, within drop_lateral metres / drop_angle rad of the goal
    max_drop: float = 0.1
    # set-down along the table normal: a path that ends moving sideways while within this height of its final
    # pose (the sparse demo waypoints cut the corner over a peg or a container's rim) is replaced from there by
    # a move at that height to above the goal and a straight descent (0 switches it off)
    set_down_height: float = 0.1
    # ... or, for a path that never rises that high over its end (a charger carried 4-6 cm above its socket),
    # from its last waypoint at >= 80 % of its greatest height over the end, when that is >= set_down_min
    set_down_min: float = 0.02
    drop_lateral: float = 0.008
    drop_angle: float = 0.2


@dataclass(frozen=True)
class MotionPlan:
    """The robot motion of one run, arm base frame.

    ``grasp_T_base_ee`` (4, 4) the chosen grasp; ``T_object_ee`` (4, 4) the hand in the object frame;
    ``ee_path`` (N, 4, 4) the densified end-effector poses of the follow phase; ``approach`` / ``follow``
    / ``retreat`` timed joint trajectories; ``grasp_index`` the rank of the chosen grasp; ``tried`` how
    many were checked; ``rejections`` reason -> count for the grasps skipped.
    """

    grasp_T_base_ee: np.ndarray
    grasp_width: float
    T_object_ee: np.ndarray
    ee_path: np.ndarray
    approach: TimedPath
    follow: TimedPath
    retreat: TimedPath
    grasp_index: int
    tried: int
    rejections: dict[str, int]
    joint_margin: float = float("nan")  # radians: the smallest distance to a joint limit along the whole plan
    grasp_opening: float = 0.08  # metres between the pads on the approach and at the release
    drop_height: float = 0.0  # metres the object falls from an early release above its goal (0: none)
    approach_in_s: float = 0.0  # seconds at the end of ``approach`` that are the straight move in from the pre-grasp


def _posture_seeds(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, n: int) -> list[np.ndarray]:
    """``q`` and up to ``n - 1`` postures that differ in the redundant elbow angle and the last wrist
    joints (clipped into the limits): IK seeded from them lands on different points of the self-motion
    manifold, so a path that runs into a wrist limit from one has room from another."""
    out = [np.asarray(q, dtype=np.float64)]
    offsets = [
        np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.4]),
        np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.4]),
        np.array([0.0, 0.0, 0.8, 0.0, -0.8, 0.0, 0.0]),
        np.array([0.0, 0.0, -0.8, 0.0, 0.8, 0.0, 0.0]),
        np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.6, 0.0]),
    ]
    for d in offsets[: max(n - 1, 0)]:
        out.append(np.clip(out[0] + d, lo + 0.05, hi - 0.05))
    return out


def _lift_off(dense: np.ndarray, cfg: PlanConfig) -> np.ndarray:
    """Clear the support first: when the follow path starts by moving the hand sideways while it is
    within ``cfg.lift_height`` of its start height, that start is replaced by a straight rise along
    +z (the table normal, arm base frame) to the height the path reaches there, then the path.

    Only the first waypoints whose height gain is below ``lift_height`` are touched, and only when the
    path rises at all (an articulated pull that stays level is left as it is)."""
    z0 = float(dense[0, 2, 3])
    rise = dense[:, 2, 3] - z0
    if len(dense) < 3 or rise.max() < cfg.lift_height:
        return dense
    k = int(np.argmax(rise >= cfg.lift_height))  # first waypoint at the lift height
    lateral = float(np.linalg.norm(dense[k, :2, 3] - dense[0, :2, 3]))
    if lateral < cfg.lift_height:  # already (nearly) vertical
        return dense
    up = dense[0].copy()
    up[2, 3] = dense[k, 2, 3]
    up[:3, :3] = dense[0, :3, :3]
    head = interpolate_poses(np.stack([dense[0], up]), max_step=cfg.max_step, max_angle=cfg.max_angle)
    bridge = interpolate_poses(np.stack([up, dense[k]]), max_step=cfg.max_step, max_angle=cfg.max_angle)
    return np.concatenate([head, bridge[1:], dense[k + 1 :]])


def _set_down(T_bo: np.ndarray, cfg: PlanConfig) -> np.ndarray:
    """(T, 4, 4) object poses -> the same path ending in a straight descent onto the last pose: from the last
    waypoint ``k`` at least ``min(set_down_height, 0.8 h_top)`` above the goal (``h_top``: the path's greatest
    height over its end), the object moves level to above the goal (turning to the goal's orientation) and
    descends in 1 cm steps. An insertion is a straight descent even where the demonstration's sampled frames
    cut the corner from the carry height into the socket. Unchanged when ``h_top < set_down_min`` (a level
    pull, a pour that ends at its highest point) or the path already ends vertically (within ``drop_lateral``)."""
    if cfg.set_down_height <= 0 or len(T_bo) < 3:
        return T_bo
    h = T_bo[:, 2, 3] - T_bo[-1, 2, 3]
    h_top = float(h.max())
    if h_top < cfg.set_down_min:
        return T_bo
    high = np.nonzero(h >= min(cfg.set_down_height, 0.8 * h_top))[0]
    k = int(high[-1])
    if k == len(T_bo) - 1 or float(np.linalg.norm(T_bo[k, :2, 3] - T_bo[-1, :2, 3])) <= cfg.drop_lateral:
        return T_bo
    steps = max(2, int(np.ceil(h[k] / 0.01)) + 1)
    down = np.repeat(T_bo[-1][None], steps, axis=0)
    down[:, 2, 3] = np.linspace(T_bo[k, 2, 3], T_bo[-1, 2, 3], steps)
    return np.concatenate([T_bo[: k + 1], down])


def _early_release(T_bo: np.ndarray, T_obj_ee: np.ndarray, palm_hits: object, cfg: PlanConfig) -> np.ndarray | None:
    """The object path (1 cm steps) cut at the last pose that keeps the palm clear, when releasing there drops
    the object onto its goal: straight down (within ``drop_lateral`` / ``drop_angle`` of the last pose), at
    most ``max_drop``, and the path after the cut only descends. None when no such release exists."""
    dense = interpolate_poses(T_bo, max_step=0.01, max_angle=0.05)
    ee = np.einsum("tij,jk->tik", dense, T_obj_ee)
    n = len(ee)

    def clear(j: int) -> bool:
        path = _lift_off(interpolate_poses(ee[: j + 1], max_step=0.025, max_angle=0.1), cfg)
        return not palm_hits(path)  # type: ignore[operator]

    if n < 3 or not clear(1):
        return None
    lo, hi = 1, n - 1  # clear(lo) holds, clear(hi) does not (the whole path hits)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if clear(mid):
            lo = mid
        else:
            hi = mid
    end = dense[-1]
    p = dense[lo]
    lateral = float(np.linalg.norm(p[:2, 3] - end[:2, 3]))
    height = float(p[2, 3] - end[2, 3])
    c = np.clip((np.trace(p[:3, :3].T @ end[:3, :3]) - 1) / 2, -1.0, 1.0)
    descending = bool(np.all(np.diff(dense[lo:, 2, 3]) <= 1e-3))
    if lateral <= cfg.drop_lateral and 0.0 < height <= cfg.max_drop and np.arccos(c) <= cfg.drop_angle and descending:
        return dense[: lo + 1]
    return None


class _PalmCheck:
    """Does the Panda palm (the box behind the finger bases, tool frame: |x| <= 3.5 cm, |y| <= 10.5 cm,
    z in [-15.5, -4.5] cm, as the grasp sampler's) come within ``clearance`` of an obstacle point at any
    of the poses? Exact box test on the obstacle points near each pose (no sampling of the palm)."""

    HALF = np.array([0.035, 0.105])
    Z = (-0.155, -0.045)

    def __init__(self, obstacles: np.ndarray, clearance: float) -> None:
        from scipy.spatial import cKDTree

        self.points = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)
        self.tree = cKDTree(self.points)
        self.clearance = float(clearance)
        c = self.clearance
        self.reach = float(np.linalg.norm([self.HALF[0] + c, self.HALF[1] + c, (self.Z[1] - self.Z[0]) / 2 + c]))

    def __call__(self, poses: np.ndarray) -> bool:
        """True when an obstacle is near the palm at a pose more than 2 cm from the first (the grasp
        pose and its straight approach are checked by the grasp sampler with its own margin)."""
        far = np.linalg.norm(poses[:, :3, 3] - poses[0, :3, 3], axis=1) > 0.02
        c = self.clearance
        zc = 0.5 * (self.Z[0] + self.Z[1])
        for T in poses[far]:
            centre = T[:3, 3] + zc * T[:3, 2]
            idx = self.tree.query_ball_point(centre, self.reach)
            if not idx:
                continue
            local = (self.points[idx] - T[:3, 3]) @ T[:3, :3]
            inside = (
                (np.abs(local[:, 0]) < self.HALF[0] + c)
                & (np.abs(local[:, 1]) < self.HALF[1] + c)
                & (local[:, 2] > self.Z[0] - c)
                & (local[:, 2] < self.Z[1] + c)
            )
            if inside.any():
                return True
        return False


def _rot_z_pi() -> np.ndarray:
    T = np.eye(4)
    T[0, 0] = T[1, 1] = -1.0
    return T


def plan_motion(
    kin: object,
    grasps_T_base_ee: list[np.ndarray],
    *,
    grasp_widths: list[float] | None = None,
    grasp_openings: list[float] | None = None,
    T_base_object: np.ndarray,
    q_start: np.ndarray,
    q_via: np.ndarray | None = None,
    config: PlanConfig | None = None,
    ik_config: object | None = None,
    obstacles: np.ndarray | None = None,
) -> MotionPlan:
    """Pick the first ranked grasp whose pre-grasp, grasp and every follow waypoint are reachable.

    Args:
        kin: :class:`ditto_core.robot.panda.PandaKinematics`.
        grasps_T_base_ee: ranked grasp poses (4, 4), arm base frame, best first.
        T_base_object: (T, 4, 4) warped object poses in the base frame (``T_base_cam @ T_cam_object(t)``).
        q_start: (7,) the arm's current configuration.
        q_via: (V, 7) joint waypoints of the free motion before the pre-grasp (e.g. unfolding the arm
            from its observation pose); the pre-grasp IK is seeded from the last one.
        obstacles: (M, 3) observed scene points (base frame) that do not move with the object (the live
            cloud without the object's mask); a variant whose palm comes within ``palm_clearance`` of one
            anywhere along the follow path (a mug tipped over a bowl with the hand inside it) is rejected.
    Raises:
        NoReachableGrasp: no grasp passed (the message counts the reasons).
    """
    import time

    from ditto_core.errors import NoReachableGrasp
    from ditto_core.robot.ik import IKConfig, solve_ik, solve_path

    cfg = config or PlanConfig()
    ikc = ik_config if isinstance(ik_config, IKConfig) else IKConfig()
    T_bo = _set_down(np.asarray(T_base_object, dtype=np.float64).reshape(-1, 4, 4), cfg)
    q_start = np.asarray(q_start, dtype=np.float64)
    via = np.zeros((0, 7)) if q_via is None else np.asarray(q_via, dtype=np.float64).reshape(-1, 7)
    q_seed = via[-1] if len(via) else q_start
    rejections: dict[str, int] = {}
    t0 = time.process_time()  # CPU time: the budget means the same on a loaded machine
    quick = IKConfig(**{**ikc.__dict__, "restarts": 2})
    lo = np.asarray(kin.lower)  # type: ignore[attr-defined]
    hi = np.asarray(kin.upper)  # type: ignore[attr-defined]
    seeds = _posture_seeds(q_seed, lo, hi, cfg.posture_seeds)
    palm_hits = _PalmCheck(obstacles, cfg.palm_clearance) if obstacles is not None and len(obstacles) else None
    tried = 0

    def candidate(Tg: np.ndarray, seed: np.ndarray, T_bo: np.ndarray) -> tuple[float, tuple[np.ndarray, ...]]:
        T_pre = offset_along_approach(Tg, cfg.pregrasp_distance)
        pre = solve_ik(kin, T_pre, q_seed=seed, config=quick, posture=seed)  # type: ignore[arg-type]
        T_obj_ee = np.linalg.inv(T_bo[0]) @ Tg
        ee = np.einsum("tij,jk->tik", T_bo, T_obj_ee)
        dense_in = interpolate_poses(np.stack([T_pre, Tg]), max_step=cfg.max_step, max_angle=cfg.max_angle)
        q_in = solve_path(kin, dense_in[1:], q_start=pre.q, config=ikc)  # type: ignore[arg-type]
        dense_follow = interpolate_poses(ee, max_step=cfg.max_step, max_angle=cfg.max_angle)
        dense_follow = _lift_off(dense_follow, cfg)
        q_follow = solve_path(kin, dense_follow[1:], q_start=q_in[-1], config=ikc)  # type: ignore[arg-type]
        T_end = dense_follow[-1]
        dense_out = interpolate_poses(
            np.stack([T_end, offset_along_approach(T_end, cfg.retreat_distance)]),
            max_step=cfg.max_step,
            max_angle=cfg.max_angle,
        )
        q_out = solve_path(kin, dense_out[1:], q_start=q_follow[-1], config=ikc)  # type: ignore[arg-type]
        qs = np.vstack([pre.q, q_in, q_follow, q_out])
        margin = float(np.min(np.minimum(qs - lo, hi - qs)))
        return margin, (pre.q, q_in, q_follow, q_out, dense_follow)

    for idx, Tg0 in enumerate(grasps_T_base_ee[: cfg.max_grasps_tried]):
        if time.process_time() - t0 > cfg.time_budget:
            rejections["time budget"] = rejections.get("time budget", 0) + 1
            break
        tried += 1
        if palm_hits is not None:
            # the palm box is symmetric under the half turn below: one check serves both hand orientations
            T_obj_ee0 = np.linalg.inv(T_bo[0]) @ np.asarray(Tg0)
            ee0 = np.einsum("tij,jk->tik", T_bo, T_obj_ee0)
            # checked every 2.5 cm / 0.1 rad: the palm samples' query radius covers the gaps in between
            path0 = _lift_off(interpolate_poses(ee0, max_step=0.025, max_angle=0.1), cfg)
            if palm_hits(path0):
                cut = _early_release(T_bo, T_obj_ee0, palm_hits, cfg)
                if cut is None:
                    rejections["palm collides along the path"] = rejections.get("palm collides along the path", 0) + 1
                    continue
                T_bo_g = cut
                drop = float(cut[-1, 2, 3] - T_bo[-1, 2, 3])
            else:
                T_bo_g, drop = T_bo, 0.0
        else:
            T_bo_g, drop = T_bo, 0.0
        # the hand is symmetric under a half turn about its approach axis, and the arm has one redundant
        # degree of freedom (the elbow's self-motion): every grasp is tried in both hand orientations and
        # from several postures, and the variant whose whole path keeps the largest joint-limit margin wins
        best: tuple[float, tuple[np.ndarray, ...], np.ndarray] | None = None
        for Tg in (np.asarray(Tg0), np.asarray(Tg0) @ _rot_z_pi()):
            for seed in seeds:
                try:
                    margin, parts = candidate(Tg, seed, T_bo_g)
                except IKFailed as exc:
                    key = (
                        "unreachable pre-grasp"
                        if "no joint configuration" in str(exc)
                        else "path not continuous/reachable"
                    )
                    rejections[key] = rejections.get(key, 0) + 1
                    continue
                if best is None or margin > best[0]:
                    best = (margin, parts, Tg)
                if margin >= cfg.good_margin:
                    break  # comfortable: no need to look at the other postures of this hand orientation
            if best is not None and best[0] >= cfg.good_margin:
                break
        if best is None:
            continue
        _, (q_pre, q_in, q_follow, q_out, dense_follow), Tg = best
        vmax = kin.velocity_limit  # type: ignore[attr-defined]
        amax = kin.acceleration_limit  # type: ignore[attr-defined]
        free = time_parameterize(np.vstack([q_start, *via, q_pre]), v_max=vmax, a_max=amax, speed=cfg.free_speed)
        inward = time_parameterize(np.vstack([q_pre, q_in]), v_max=vmax, a_max=amax, speed=cfg.contact_speed)
        approach = concat(free, inward)
        follow = time_parameterize(np.vstack([q_in[-1], q_follow]), v_max=vmax, a_max=amax, speed=cfg.contact_speed)
        retreat = time_parameterize(np.vstack([q_follow[-1], q_out]), v_max=vmax, a_max=amax, speed=cfg.contact_speed)
        return MotionPlan(
            grasp_T_base_ee=Tg,
            grasp_width=float(grasp_widths[idx]) if grasp_widths is not None else float("nan"),
            grasp_opening=float(grasp_openings[idx]) if grasp_openings is not None else 0.08,
            T_object_ee=np.linalg.inv(T_bo[0]) @ Tg,
            drop_height=drop,
            ee_path=dense_follow,
            approach=approach,
            follow=follow,
            retreat=retreat,
            grasp_index=idx,
            tried=tried,
            rejections=rejections,
            joint_margin=float(best[0]),
            approach_in_s=inward.duration,
        )
    reasons = ", ".join(f"{k}: {v}" for k, v in rejections.items()) or "no candidates"
    raise NoReachableGrasp(
        f"none of the {tried} best-ranked grasps (of {len(grasps_T_base_ee)}) is reachable along the whole "
        f"trajectory ({reasons})"
    )
