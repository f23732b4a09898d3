"""Measure the segmentation against rendered ground truth: ``python -m ditto_core.segment.evaluate DATA_DIR``.

For every episode with ``gt/`` (``ditto bench make`` output; ``--make`` renders one demonstration per
task first) it reports:

- object / secondary mask IoU on sampled *occluded* frames: frames where the hand touches or covers
  the object (GT hand within ``--near`` px of the GT object) and at least ``--min-visible`` of the
  object's first-frame pixels are still visible (a fully hidden object has no meaningful IoU);
- hand IoU on frames with a GT hand, and how often a hand-free frame is reported as such;
- ``t_start``/``t_stop`` errors in frames against the GT grasp/release;
- seconds per frame, wall and CPU (this process, all threads), without the start-up; the start-up separately:
  once per run (:func:`~ditto_core.segment.warm_up` before the first episode: mediapipe's import and first model
  run, lazily imported libraries; so no episode carries it, whatever the order) and per episode (starting its
  hand detector, what every call of ``segment_recording`` pays);
- the trajectory (``ditto_core.trajectory.extract_trajectory``, GT timing, failed steps as identity) from our
  masks versus from the GT masks, both against the GT motion, with the product's T = 11 sampled frames and with
  every frame of the grasp (the stress test): :func:`motion_error`, the mean displacement of the GT object's
  points under the chained motions since the first sampled frame (origin-independent), its rotation angle, and
  whether ours loses at most 20 % (:func:`loses_at_most`; the target is judged on the product's T = 11), counted
  for the point displacement (translation and rotation together) and for the rotation angle alone.

Writes a JSON file and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ditto_core.recording import MaskKind, Recording, TimeSteps
from ditto_core.rigid import rotation_angle

__all__ = ["evaluate_episode", "gt_object_points", "loses_at_most", "main", "motion_error", "origin_offset"]


def iou(a: np.ndarray | None, b: np.ndarray | None) -> float:
    """Intersection over union of two (H, W) bool masks (1.0 when both are empty; None = empty)."""
    if b is None:
        return 1.0 if a is None or not a.any() else 0.0
    a = np.zeros_like(b) if a is None else a
    u = int((a | b).sum())
    return float((a & b).sum()) / u if u else 1.0


def _with_masks(rec: Recording, masks: dict[MaskKind, dict[int, np.ndarray]], ts: TimeSteps) -> Recording:
    def load(kind: MaskKind, i: int) -> np.ndarray | None:
        return masks.get(kind, {}).get(i)

    return replace(rec, load_mask=load, time_steps=ts)


def _step_error(traj: Any, gt: Any) -> float:
    """Mean per-step motion error (m): the GT object centroid moved by ours vs by the GT motion."""
    errs = []
    for t, M in enumerate(traj.motions):
        a, b = traj.frames[t], traj.frames[t + 1]
        c = gt.object_centroid_cam[a]
        if not np.all(np.isfinite(c)):
            c = gt.T_cam_object[a][:3, 3]
        M = np.asarray(M, dtype=np.float64)
        G = gt.motion(a, b)
        errs.append(float(np.linalg.norm(M[:3, :3] @ c + M[:3, 3] - (G[:3, :3] @ c + G[:3, 3]))))
    return float(np.mean(errs)) if errs else float("nan")


def origin_offset(traj: Any, gt: Any) -> float:
    """Distance (m) between the trajectory's object-frame origin (the centroid of the points of the mask it was
    extracted from, first sampled frame) and the GT visible centroid there.

    The chained *poses* of two trajectories differ by this much even when their motions agree, so comparing
    poses (``_traj_error``) charges a mask's centroid shift as motion error; :func:`motion_error` does not."""
    f0 = traj.frames[0]
    c = gt.object_centroid_cam[f0]
    if not np.all(np.isfinite(c)):
        c = gt.T_cam_object[f0][:3, 3]
    return float(np.linalg.norm(np.asarray(traj.T_cam_object[0], dtype=np.float64)[:3, 3] - c))


def motion_error(traj: Any, gt: Any, points: np.ndarray) -> dict[str, Any]:
    """Origin-independent error of a trajectory's chained motions against the GT motions.

    For every sampled frame f the chained camera-frame motion since the first sampled frame f0,
    ``M_f = T_cam_object(f) T_cam_object(f0)^-1``, and the GT motion ``G_f = gt.motion(f0, f)`` move the same
    points (the GT object's points at f0, camera frame): the error at f is their mean displacement
    ``mean_i |M_f p_i - G_f p_i|`` (m), plus the rotation angle of ``R(M_f)^T R(G_f)`` (rad). Both are invariant
    to the trajectory's choice of object-frame origin and orientation (the T_cam_object(f0) factor cancels),
    so trajectories from two mask sets are judged by the same points.

    Args:
        traj: a TrajDocument (``frames``, ``T_cam_object``).
        gt: the episode's GroundTruth.
        points: (P, 3) metres, camera frame at ``traj.frames[0]``; P >= 1.

    Returns:
        ``point_m`` and ``rotation_rad`` (means over the sampled frames, f0's zero included), and the per-frame
        ``point_per_frame_m``.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(traj.T_cam_object, dtype=np.float64)
    T0_inv = np.linalg.inv(T[0])
    f0 = traj.frames[0]
    pe, re = [], []
    for f, Tf in zip(traj.frames, T, strict=True):
        M, G = Tf @ T0_inv, gt.motion(f0, f)
        d = (P @ M[:3, :3].T + M[:3, 3]) - (P @ G[:3, :3].T + G[:3, 3])
        pe.append(float(np.linalg.norm(d, axis=1).mean()))
        R = M[:3, :3].T @ G[:3, :3]
        re.append(rotation_angle(R))
    return {"point_m": float(np.mean(pe)), "rotation_rad": float(np.mean(re)), "point_per_frame_m": pe}


def gt_object_points(rec: Recording, episode_dir: str | Path, gt: Any, frame: int) -> np.ndarray:
    """(P, 3) the GT object's points at ``frame``: its GT mask lifted with the recording's depth; the GT visible
    centroid (or the body origin) alone when the GT mask has no valid depth there (hidden in the hand)."""
    from ditto_core.bench.gt import load_gt_mask
    from ditto_core.camera import lift_depth

    m = load_gt_mask(episode_dir, MaskKind.OBJECT, frame)
    if m is not None and m.any():
        pts, _ = lift_depth(rec.depth(frame), rec.intrinsics, m)
        if len(pts):
            return pts
    c = gt.object_centroid_cam[frame]
    return (c if np.all(np.isfinite(c)) else gt.T_cam_object[frame][:3, 3]).reshape(1, 3)


def _traj_error(traj: Any, gt: Any) -> tuple[float, float]:
    """Mean translation (m) and rotation (rad) error of a TRAJ document's chained *poses* against the GT poses
    anchored at the GT visible centroid: origin-dependent (see :func:`origin_offset`), kept for the record."""
    from ditto_core.bench.gt import pipeline_poses

    G = pipeline_poses(gt, traj.frames[0])
    te, re = [], []
    for f, T in zip(traj.frames, traj.T_cam_object, strict=True):
        T = np.asarray(T, dtype=np.float64)
        te.append(float(np.linalg.norm(T[:3, 3] - G[f][:3, 3])))
        R = T[:3, :3].T @ G[f][:3, :3]
        re.append(rotation_angle(R))
    return float(np.mean(te)), float(np.mean(re))


def _traj_row(traj: Any, gt: Any, points: np.ndarray) -> dict[str, Any]:
    te, _ = _traj_error(traj, gt)
    me = motion_error(traj, gt, points)
    return {
        "point_m": me["point_m"],
        "rotation_rad": me["rotation_rad"],
        "point_per_frame_m": me["point_per_frame_m"],
        "step_m": _step_error(traj, gt),
        "pose_translation_m": te,
        "origin_offset_m": origin_offset(traj, gt),
        "weak_steps": sum(st.weak for st in traj.steps),
        "frames": list(traj.frames),
    }


# The trajectory protocols: the product's (ExtractConfig's T = 11 sampled frames) and the stress test (every
# frame of the grasp, ~30 chained steps); failed steps as identity in both.
PROTOCOLS = ("product", "every")


def evaluate_episode(
    episode_dir: str | Path,
    *,
    samples: int = 8,
    near: int = 10,
    min_visible: float = 0.25,
    trajectory: bool = True,
) -> dict[str, Any]:
    """Segment one rendered episode and compare with its ground truth (see module docstring)."""
    from ditto_core.bench.gt import load_ground_truth, load_gt_mask, with_gt_masks
    from ditto_core.io import load_recording
    from ditto_core.segment import segment_recording

    ep = Path(episode_dir)
    rec = load_recording(ep)
    gt = load_ground_truth(ep)
    rec = replace(rec, time_steps=TimeSteps())  # never let the GT timing in the episode leak in
    t0, c0 = time.perf_counter(), time.process_time()
    res = segment_recording(rec)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    su_wall, su_cpu = res.report.startup_seconds, res.report.startup_cpu_seconds
    n = rec.num_frames
    gmask: dict[MaskKind, list[np.ndarray | None]] = {k: [load_gt_mask(ep, k, i) for i in range(n)] for k in MaskKind}
    obj0 = gmask[MaskKind.OBJECT][0]
    full = int(obj0.sum()) if obj0 is not None else 0
    k = np.ones((2 * near + 1, 2 * near + 1), np.uint8)
    eligible = []
    for i in range(n):
        go, gh = gmask[MaskKind.OBJECT][i], gmask[MaskKind.HAND][i]
        if go is None or gh is None or full == 0 or go.sum() < min_visible * full:
            continue
        if (cv2.dilate(gh.astype(np.uint8), k).astype(bool) & go).any():
            eligible.append(i)
    pick: list[int] = []
    if eligible:
        idx = np.unique(np.linspace(0, len(eligible) - 1, samples).round().astype(int))
        pick = [eligible[j] for j in idx]
    out: dict[str, Any] = {
        "episode": str(ep),
        "task": gt.task,
        "frames": n,
        "sampled_frames": pick,
        # per frame without the episode's start-up (its hand detector's; reported below)
        "seconds_per_frame": (wall - su_wall) / n,
        # CPU seconds of this process (all its threads): the fair number on a shared, loaded machine
        "cpu_seconds_per_frame": (cpu - su_cpu) / n,
        "startup_seconds": su_wall,
        "startup_cpu_seconds": su_cpu,
        "total_seconds": wall,
        "total_cpu_seconds": cpu,
        "object_source": res.report.object_source,
        "secondary_source": res.report.secondary_source,
        "warnings": res.report.warnings[:5],
    }
    out["object_iou"] = [iou(res.masks[MaskKind.OBJECT].get(i), gmask[MaskKind.OBJECT][i]) for i in pick]
    all_obj = [iou(res.masks[MaskKind.OBJECT].get(i), g) for i, g in enumerate(gmask[MaskKind.OBJECT]) if g is not None]
    out["object_iou_all"] = float(np.mean(all_obj))
    if gmask[MaskKind.SECONDARY][0] is not None:
        out["secondary_iou"] = [iou(res.masks[MaskKind.SECONDARY].get(i), gmask[MaskKind.SECONDARY][i]) for i in pick]
    else:  # the task has no secondary object: did we say "none"?
        out["secondary_none_correct"] = not any(m.any() for m in res.masks[MaskKind.SECONDARY].values())
    # frames of the grasp (GT timing) where our object mask is empty: extraction has no support there
    out["empty_object_frames"] = [
        i
        for i in range(gt.t_grasp, gt.t_release + 1)
        if (m := res.masks[MaskKind.OBJECT].get(i)) is None or not m.any()
    ]
    hand_gt = gmask[MaskKind.HAND]
    hand_ious = [iou(res.masks[MaskKind.HAND].get(i), g) for i, g in enumerate(hand_gt) if g is not None and g.any()]
    out["hand_iou"] = float(np.mean(hand_ious)) if hand_ious else None
    free = [i for i, g in enumerate(hand_gt) if g is not None and not g.any()]
    out["hand_free_reported"] = (
        float(np.mean([res.report.frames[i].hand.value == "none" for i in free])) if free else None
    )
    ts = res.time_steps
    out["t_start"], out["t_stop"] = ts.t_start, ts.t_stop
    out["gt_t_start"], out["gt_t_stop"] = gt.t_grasp, gt.t_release
    out["t_start_error"] = None if ts.t_start is None else int(ts.t_start - gt.t_grasp)
    out["t_stop_error"] = None if ts.t_stop is None else int(ts.t_stop - gt.t_release)
    if trajectory:
        from ditto_core.trajectory import ExtractConfig, extract_trajectory

        gts = TimeSteps(t_start=gt.t_grasp, t_stop=gt.t_release)
        recs = {"gt": replace(with_gt_masks(rec, ep), time_steps=gts), "ours": _with_masks(rec, res.masks, gts)}
        for proto in PROTOCOLS:
            frames = ExtractConfig().frames if proto == "product" else gt.t_release - gt.t_grasp + 1
            ecfg = ExtractConfig(frames=frames, on_failure="identity")
            try:
                trs = {name: extract_trajectory(r, ecfg) for name, r in recs.items()}
                pts = gt_object_points(rec, ep, gt, trs["gt"].frames[0])
                out[f"traj_{proto}"] = {name: _traj_row(tr, gt, pts) for name, tr in trs.items()}
            except Exception as exc:  # noqa: BLE001 - reported per episode, the evaluation goes on
                out[f"traj_{proto}_error"] = f"{type(exc).__name__}: {exc}"
    return out


def loses_at_most(gt_err: float, our_err: float, tol: float = 0.2) -> bool:
    """The target's test: the error from our masks is at most ``1 + tol`` times the GT masks' (or smaller)."""
    return bool(our_err <= (1.0 + tol) * gt_err)


def _traj_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for proto in PROTOCOLS:
        rs = [r[f"traj_{proto}"] for r in rows if f"traj_{proto}" in r]
        if not rs:
            continue
        for key, unit in (("point_m", "mm"), ("rotation_rad", "mrad"), ("step_m", "mm")):
            for name in ("gt", "ours"):
                out[f"traj_{proto}_{key.split('_')[0]}_{unit}_{name}_masks"] = 1000 * float(
                    np.mean([t[name][key] for t in rs])
                )
        # "accuracy" of the target: the points' displacement (translation and rotation together) and, on its own,
        # the rotation angle; both counts are reported
        ok = sum(loses_at_most(t["gt"]["point_m"], t["ours"]["point_m"]) for t in rs)
        out[f"traj_{proto}_ours_within_20pct"] = f"{ok}/{len(rs)}"
        ok_r = sum(loses_at_most(t["gt"]["rotation_rad"], t["ours"]["rotation_rad"]) for t in rs)
        out[f"traj_{proto}_ours_rotation_within_20pct"] = f"{ok_r}/{len(rs)}"
    return out


def _clock(fn: Any) -> tuple[float, float]:
    """(wall, CPU) seconds of calling ``fn()``."""
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def cat(key: str) -> list[float]:
        return [v for r in rows for v in r.get(key, [])]

    k_none = "secondary_none_correct"
    ts = [abs(r["t_start_error"]) for r in rows if r["t_start_error"] is not None]
    tp = [abs(r["t_stop_error"]) for r in rows if r["t_stop_error"] is not None]
    return {
        "episodes": len(rows),
        "object_iou_mean": float(np.mean(cat("object_iou"))) if cat("object_iou") else None,
        "secondary_iou_mean": float(np.mean(cat("secondary_iou"))) if cat("secondary_iou") else None,
        "secondary_none_correct": f"{sum(bool(r[k_none]) for r in rows if k_none in r)}"
        f"/{sum(k_none in r for r in rows)}",
        "episodes_with_empty_object_in_grasp": sum(bool(r.get("empty_object_frames")) for r in rows),
        "object_iou_tasks_ge_0.85": f"{sum(bool(r['object_iou']) and np.mean(r['object_iou']) >= 0.85 for r in rows)}"
        f"/{len(rows)}",
        "t_start_within_2": f"{sum(e <= 2 for e in ts)}/{len(rows)}",
        "t_stop_within_2": f"{sum(e <= 2 for e in tp)}/{len(rows)}",
        "seconds_per_frame_mean": float(np.mean([r["seconds_per_frame"] for r in rows])),
        "cpu_seconds_per_frame_mean": float(np.mean([r["cpu_seconds_per_frame"] for r in rows])),
        "seconds_per_frame_max": max(r["seconds_per_frame"] for r in rows),
        "cpu_seconds_per_frame_max": max(r["cpu_seconds_per_frame"] for r in rows),
        **_traj_summary(rows),
    }


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3f}"
    if isinstance(v, list):
        return f"{np.mean(v):.3f}" if v else "-"
    return str(v)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m ditto_core.segment.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("data_dir", help="benchmark directory (<task>/demo_<k>/ with gt/)")
    p.add_argument("--make", action="store_true", help="render one demonstration per task into DATA_DIR first")
    p.add_argument("--tasks", default=None, help="comma-separated task names (default: all found / all)")
    p.add_argument("--resolution", default="640x480")
    p.add_argument("--samples", type=int, default=8, help="occluded frames sampled per episode")
    p.add_argument("--no-trajectory", action="store_true", help="skip the trajectory comparison")
    p.add_argument("-o", "--output", default=None, help="JSON output (default DATA_DIR/segmentation_eval.json)")
    args = p.parse_args(argv)
    from ditto_core.bench.make import episode_dirs, make_episode, parse_resolution
    from ditto_core.scenes import TASKS

    root = Path(args.data_dir)
    tasks = args.tasks.split(",") if args.tasks else None
    if args.make:
        for task in tasks or list(TASKS):
            ep = root / task / "demo_0"
            if not (ep / "gt" / "ground_truth.json").is_file():
                print(f"rendering {task} ...", file=sys.stderr)
                make_episode(ep, task, resolution=parse_resolution(args.resolution))
    eps = episode_dirs(root, tasks)
    from ditto_core.segment import warm_up

    # the once-per-process start-up, before the first episode: no episode's per-frame time carries it
    warm_wall, warm_cpu = _clock(warm_up)
    print(f"start-up (warm_up, once per process): {warm_wall:.2f} s wall, {warm_cpu:.2f} s CPU", file=sys.stderr)
    rows = []
    for dirs in eps.values():
        for ep in dirs:
            if not (Path(ep) / "gt" / "ground_truth.json").is_file():
                continue
            print(f"evaluating {ep} ...", file=sys.stderr)
            rows.append(evaluate_episode(ep, samples=args.samples, trajectory=not args.no_trajectory))
    summary = {"startup_seconds": warm_wall, "startup_cpu_seconds": warm_cpu, **_summary(rows)}
    out = Path(args.output) if args.output else root / "segmentation_eval.json"
    out.write_text(json.dumps({"summary": summary, "episodes": rows}, indent=1, default=str))
    print(
        "| task | object IoU | secondary IoU / none ok | hand IoU | t_start err | t_stop err | empty obj in grasp "
        "| s/frame wall / CPU | start-up wall / CPU (s) | motion err T=11 GT / ours (mm) | rot T=11 GT / ours (mrad) "
        "| motion err every frame GT / ours (mm) | rot every frame GT / ours (mrad) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        cols = []
        for proto, keys in (("product", ("point_m", "rotation_rad")), ("every", ("point_m", "rotation_rad"))):
            t = r.get(f"traj_{proto}")
            for key in keys:
                if t is None:
                    cols.append(str(r.get(f"traj_{proto}_error", "-")))
                    continue
                g, o = t["gt"][key] * 1000, t["ours"][key] * 1000
                mark = "" if loses_at_most(g, o) else " (> +20 %)"
                cols.append(f"{g:.2f} / {o:.2f}{mark}")
        sec = _fmt(r.get("secondary_iou"))
        if "secondary_none_correct" in r:
            sec = "none: " + ("yes" if r["secondary_none_correct"] else "NO")
        print(
            f"| {r['task']} | {_fmt(r['object_iou'])} | {sec} | {_fmt(r['hand_iou'])} | "
            f"{_fmt(r['t_start_error'])} | {_fmt(r['t_stop_error'])} | {len(r['empty_object_frames'])} | "
            f"{r['seconds_per_frame']:.3f} / {r['cpu_seconds_per_frame']:.3f} | "
            f"{r['startup_seconds']:.3f} / {r['startup_cpu_seconds']:.3f} | {' | '.join(cols)} |"
        )
    print()
    for key, v in summary.items():
        print(f"- {key}: {_fmt(v)}")
    print(f"\nwritten {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
