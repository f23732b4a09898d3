"""Ground-truth judgement of a warp in simulation, for the benchmark's tables only (never used in the loop).

The ideal warped trajectory moves the demonstration's object poses with the true relative poses of the
objects: ``T_ideal_start = T_live_cam_object @ T_demo_cam_object^-1 @ P_demo[0]`` for the start
(object-anchored) and, for the end, the same object- and secondary-anchored poses blended with the warp's
own mixing weight. The errors compare WARPED's first and last poses with these, so they measure the warp
alone, not the demo's extraction or the mixing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditto_core.documents import TrajDocument, WarpedDocument
from ditto_core.rigid import rotation_angle
from ditto_core.scenes.spec import ObjectSpec

__all__ = ["WarpJudgement", "judge_warp", "oracle_warp"]


@dataclass(frozen=True)
class WarpJudgement:
    start_error_m: float
    start_error_deg: float
    end_error_m: float | None
    end_error_deg: float | None
    ok: bool
    reason: str


def _err(A: np.ndarray, B: np.ndarray) -> tuple[float, float]:
    """(distance m, angle deg) between two poses."""
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), float(np.degrees(rotation_angle(A[:3, :3].T @ B[:3, :3])))


def judge_warp(
    warped: WarpedDocument,
    traj: TrajDocument,
    demo_episode: str | Path,
    live: object,
    *,
    tol_m: float = 0.02,
    tol_deg: float = 15.0,
) -> WarpJudgement:
    """Errors of the warped start and end poses against the ideal ones (``live``: a LiveScene).

    The ideal trajectory is what the warp would give with the true demo->live transforms and the warp's
    own mixing weights (``warped.alpha``): object-anchored at the start, blended towards the secondary
    anchor at the end exactly as the estimate is. A turn of an object about its own vertical axis that
    maps its shape onto itself (``ObjectSpec.yaw_symmetries``: a ball, a can, a twelve-stave cup, a box's half
    turn) cannot be observed and changes nothing physically, so each anchor's error is the smallest over
    those turns. Without a secondary object the end pose is judged against the object-anchored ideal.
    """
    from ditto_core.bench.gt import load_ground_truth
    from ditto_core.mixing import blend_poses

    gt = load_ground_truth(demo_episode)
    spec = live.spec  # type: ignore[attr-defined]
    T_cw = np.linalg.inv(live.T_world_cam)  # type: ignore[attr-defined]
    P = traj.poses()
    W = warped.poses()
    f0 = traj.start_frame

    def anchors(body: ObjectSpec, T_demo_cam_body: np.ndarray) -> list[np.ndarray]:
        # T_live_demo for every unobservable turn of the body about its own z axis
        return [S @ np.linalg.inv(T_demo_cam_body) for S in body.symmetric_poses(T_cw @ body.T_world_body)]

    obj_rel = anchors(spec.manipulated, gt.T_cam_object[f0])
    errs0 = [_err(W[0], T @ P[0]) for T in obj_rel]
    e0, a0 = min(e for e, _ in errs0), min(a for _, a in errs0)
    alpha_end = float(warped.alpha[-1]) if warped.alpha else 1.0
    sec_rel: list[np.ndarray] = []
    if spec.secondary is not None and gt.T_cam_secondary is not None and traj.has_secondary:
        sec_rel = anchors(spec.secondary, gt.T_cam_secondary[f0])
    ends = []
    for To in obj_rel:
        end_o = (To @ P[-1])[None]
        if not sec_rel or alpha_end >= 1.0:
            ends.append(end_o[0])
            continue
        for Ts in sec_rel:
            ends.append(blend_poses(end_o, (Ts @ P[-1])[None], np.array([alpha_end]))[0])
    errs = [_err(W[-1], E) for E in ends]
    e1, a1 = min(errs, key=lambda ea: ea[0] / tol_m + ea[1] / tol_deg)
    bad = []
    # the start is judged by position: its rotation shows up in the end pose
    if e0 > tol_m:
        bad.append(f"start off by {e0 * 100:.1f} cm")
    if e1 > tol_m * 2.5 or a1 > tol_deg:
        bad.append(f"end off by {e1 * 100:.1f} cm / {a1:.0f} deg")
    return WarpJudgement(e0, a0, e1, a1, not bad, "; ".join(bad))


def oracle_warp(traj: TrajDocument, demo_episode: str | Path, live: object) -> WarpedDocument:
    """A WARPED document from the **true** demo->live object poses (an upper bound for the robot part).

    The relative transforms of :func:`judge_warp`'s ideal poses replace the estimated ones; mixing,
    hand position and everything after are the core's (:func:`ditto_core.mixing.blend_poses`). Used only
    by ``ditto bench sim --oracle-warp`` to separate robot failures from perception failures.
    """
    from ditto_core.bench.gt import load_ground_truth
    from ditto_core.documents import IntrinsicsDoc, as_nested
    from ditto_core.mixing import blend_poses, mixing_weights
    from ditto_core.warp import WarpConfig

    mixing = WarpConfig().mixing  # the same blending as the estimated warp
    gt = load_ground_truth(demo_episode)
    spec = live.spec  # type: ignore[attr-defined]
    T_cw = np.linalg.inv(live.T_world_cam)  # type: ignore[attr-defined]
    P = traj.poses()
    f0 = traj.start_frame
    T_lo = T_cw @ spec.manipulated.T_world_body @ np.linalg.inv(gt.T_cam_object[f0])
    anchored_o = np.einsum("ij,tjk->tik", T_lo, P)
    final, anchored_s, T_ls = anchored_o, None, None
    alpha = np.ones(len(P))
    if traj.has_secondary and spec.secondary is not None and gt.T_cam_secondary is not None:
        T_ls = T_cw @ spec.secondary.T_world_body @ np.linalg.inv(gt.T_cam_secondary[f0])
        anchored_s = np.einsum("ij,tjk->tik", T_ls, P)
        alpha = mixing_weights(len(P), mixing)
        final = blend_poses(anchored_o, anchored_s, alpha)
    hand = None
    if traj.hand_in_object is not None:
        h = np.append(np.asarray(traj.hand_in_object, dtype=np.float64), 1.0)
        hand = [float(x) for x in (T_lo @ P[0] @ h)[:3]]
    K = live.recording.intrinsics  # type: ignore[attr-defined]
    return WarpedDocument(
        traj_episode=traj.episode,
        live="oracle",
        frames=list(traj.frames),
        T_cam_object=[as_nested(T) for T in final],
        T_cam_object_object_anchored=[as_nested(T) for T in anchored_o],
        T_cam_object_secondary_anchored=None if anchored_s is None else [as_nested(T) for T in anchored_s],
        T_live_demo_object=as_nested(T_lo),
        T_live_demo_secondary=None if T_ls is None else as_nested(T_ls),
        alpha=[float(a) for a in alpha],
        mixing=mixing if anchored_s is not None else "none",
        hand_cam=hand,
        method="oracle",
        intrinsics=IntrinsicsDoc(**K.to_dict()),
        warnings=["oracle warp from the simulator's true poses (benchmark upper bound, not the loop)"],
    )
