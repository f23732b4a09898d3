"""Inverse kinematics of the Panda with Pinocchio: damped least squares / Levenberg-Marquardt.

The paper solves IK with KDL through MoveIt (Sec. III-C, "Motion Planning and Robot Control"); here a
Levenberg-Marquardt iteration on the 6D pose error with

* adaptive damping ``lambda = damping + err^2`` (Sugihara 2011), which stays well-conditioned near
  singularities and converges quadratically away from them,
* joint limits enforced by projecting every iterate into ``[lower + margin, upper - margin]``,
* a null-space pull towards a comfortable posture (the seed, else :data:`Q_HOME`) so the redundant
  7th degree of freedom does not drift into the limits along a path,
* random restarts for an isolated pose, and for a path: each waypoint seeded from the previous
  solution, a solution that jumps more than ``max_joint_step`` in any joint is rejected (continuity).

Poses are ``T_base_tcp`` (4, 4) float64, metres, base frame of the arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditto_core.errors import IKFailed
from ditto_core.mixing import so3_log
from ditto_core.robot.panda import Q_HOME, PandaKinematics

__all__ = ["IKConfig", "IKResult", "pose_error", "solve_ik", "solve_path"]


@dataclass(frozen=True)
class IKConfig:
    max_iters: int = 150  # LM iterations per attempt
    tol_pos: float = 1e-4  # metres: converged when below (the tests ask < 1 mm)
    tol_rot: float = 1e-3  # radians
    damping: float = 1e-4  # constant part of the LM damping
    max_step: float = 0.3  # radians: the largest joint update of one iteration
    limit_margin: float = 1e-3  # radians kept away from each joint limit
    posture_gain: float = 0.05  # null-space pull towards the posture per iteration
    restarts: int = 24  # random restarts for an isolated pose after the seed fails
    max_joint_step: float = 0.5  # radians: largest allowed change of any joint between path waypoints
    rot_weight: float = 0.5  # weight of the rotation error (metres per radian) in the least squares


@dataclass(frozen=True)
class IKResult:
    """A solution ``q`` (7,) radians with its remaining errors (metres, radians) and iterations used."""

    q: np.ndarray
    pos_err: float
    rot_err: float
    iterations: int


def pose_error(T: np.ndarray, T_target: np.ndarray) -> np.ndarray:
    """(6,) world-aligned error ``[p_target - p, log(R_target R^T)]`` between two (4, 4) poses."""
    e = np.empty(6)
    e[:3] = T_target[:3, 3] - T[:3, 3]
    e[3:] = so3_log(T_target[:3, :3] @ T[:3, :3].T)
    return e


def _attempt(
    kin: PandaKinematics, T_target: np.ndarray, q0: np.ndarray, posture: np.ndarray, cfg: IKConfig
) -> IKResult:
    lo = kin.lower + cfg.limit_margin
    hi = kin.upper - cfg.limit_margin
    q = np.clip(np.asarray(q0, dtype=np.float64), lo, hi)
    W = np.array([1.0, 1.0, 1.0, cfg.rot_weight, cfg.rot_weight, cfg.rot_weight])
    it = 0
    e = np.zeros(6)
    for it in range(1, cfg.max_iters + 1):
        T, J = kin.fk_and_jacobian(q)
        e = pose_error(T, T_target)
        if np.linalg.norm(e[:3]) < cfg.tol_pos and np.linalg.norm(e[3:]) < cfg.tol_rot:
            return IKResult(q, float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])), it)
        Jw = J * W[:, None]
        ew = e * W
        lam = cfg.damping + float(ew @ ew)
        A = Jw @ Jw.T + lam * np.eye(6)
        dq = Jw.T @ np.linalg.solve(A, ew)
        # null-space posture term: (I - J^+ J) k (posture - q)
        Jp = Jw.T @ np.linalg.solve(Jw @ Jw.T + 1e-6 * np.eye(6), np.eye(6))
        dq += (np.eye(7) - Jp @ Jw) @ (cfg.posture_gain * (posture - q))
        n = np.abs(dq).max()
        if n > cfg.max_step:
            dq *= cfg.max_step / n
        q = np.clip(q + dq, lo, hi)
    T = kin.fk(q)
    e = pose_error(T, T_target)
    return IKResult(q, float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:])), it)


def _ok(r: IKResult, cfg: IKConfig) -> bool:
    return r.pos_err < cfg.tol_pos and r.rot_err < cfg.tol_rot


def solve_ik(
    kin: PandaKinematics,
    T_target: np.ndarray,
    *,
    q_seed: np.ndarray | None = None,
    config: IKConfig | None = None,
    rng: np.random.Generator | None = None,
    posture: np.ndarray | None = None,
) -> IKResult:
    """Solve ``fk(q) == T_target`` (4, 4) base frame within the joint limits.

    Tries the seed (default :data:`Q_HOME`) first, then ``config.restarts`` random configurations.
    Raises :class:`IKFailed` with the best remaining error when none converges.
    """
    cfg = config or IKConfig()
    T_target = np.asarray(T_target, dtype=np.float64)
    if T_target.shape != (4, 4) or not np.all(np.isfinite(T_target)):
        raise IKFailed(f"target pose must be a finite 4x4 matrix, got shape {T_target.shape}")
    seed = Q_HOME if q_seed is None else np.asarray(q_seed, dtype=np.float64)
    post = seed if posture is None else posture
    rng = rng or np.random.default_rng(0)
    best = _attempt(kin, T_target, seed, post, cfg)
    if _ok(best, cfg):
        return best
    for _ in range(cfg.restarts):
        r = _attempt(kin, T_target, rng.uniform(kin.lower, kin.upper), post, cfg)
        if _ok(r, cfg):
            return r
        if r.pos_err + r.rot_err < best.pos_err + best.rot_err:
            best = r
    p = T_target[:3, 3]
    raise IKFailed(
        f"no joint configuration within the limits reaches the pose at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m "
        f"(base frame): best remaining error {best.pos_err * 1000:.1f} mm / {np.degrees(best.rot_err):.1f} deg, "
        f"needed < {cfg.tol_pos * 1000:.1f} mm / {np.degrees(cfg.tol_rot):.2f} deg"
    )


def solve_path(
    kin: PandaKinematics,
    T_targets: np.ndarray,
    *,
    q_start: np.ndarray,
    config: IKConfig | None = None,
    labels: list[str] | None = None,
) -> np.ndarray:
    """Joint path (N, 7) through the poses ``T_targets`` (N, 4, 4), continuous from ``q_start`` (7,).

    Every waypoint is seeded from the previous solution and must not move any joint by more than
    ``config.max_joint_step``; a seed failure is retried from a few perturbed seeds near the previous
    solution (never from far-away configurations, which would jump). Raises :class:`IKFailed`
    naming the first waypoint that could not be reached continuously.
    """
    cfg = config or IKConfig()
    T_targets = np.asarray(T_targets, dtype=np.float64).reshape(-1, 4, 4)
    q_prev = np.asarray(q_start, dtype=np.float64)
    out = np.empty((len(T_targets), 7))
    rng = np.random.default_rng(1)
    for i, T in enumerate(T_targets):
        name = labels[i] if labels is not None else f"waypoint {i}"
        r = _attempt(kin, T, q_prev, q_prev, cfg)
        tries = 0
        while not (_ok(r, cfg) and np.abs(r.q - q_prev).max() <= cfg.max_joint_step) and tries < 4:
            tries += 1
            seed = q_prev + rng.normal(0.0, 0.1, 7)
            r = _attempt(kin, T, seed, q_prev, cfg)
        if not _ok(r, cfg):
            p = T[:3, 3]
            raise IKFailed(
                f"{name} of {len(T_targets)} at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m (base frame) is not reachable "
                f"within the joint limits: remaining error {r.pos_err * 1000:.1f} mm / {np.degrees(r.rot_err):.1f} deg"
            )
        jump = float(np.abs(r.q - q_prev).max())
        if jump > cfg.max_joint_step:
            raise IKFailed(
                f"{name} of {len(T_targets)} needs a joint jump of {jump:.2f} rad (allowed {cfg.max_joint_step:.2f}): "
                "the path passes a singularity or a joint limit"
            )
        out[i] = r.q
        q_prev = r.q
    return out
