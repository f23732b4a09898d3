"""The paper's offline evaluation (Sec. IV-B/C, Tables I and II) plus errors against true ground truth.

For every task (a directory of episodes: DITTO-Sim or the real DITTO dataset layout):

- **Table I(a)**, within a demonstration: for consecutive sampled frames (a, b), correspondences from the
  object mask of a; *segmentation inlier rate* = % of the matched points in b inside b's object mask, *inlier
  number* = how many, runtime of the method call. Mode ``full`` is the paper's protocol (whole images); mode
  ``pipeline`` is how extraction runs it (crop around the object, everything outside both masks filled).
- **Table I(b)**, between the start frames (frame 0) of two demonstrations, every ordered pair.
- **Table II**: demonstration i's trajectory, warped to demonstration j's start frame, against j's own extracted
  trajectory (the paper's pseudo-ground truth): per step, the camera-frame rotation change (angle of
  ``dR_w dR_p^T``, radians) and the displacement of the object origin (metres) are compared.
- **True GT** (DITTO-Sim only, from ``gt/``): per-step and chained extraction error, demo->live transform
  error of object and secondary, and the warped trajectory's start and end pose errors (the end truth is the
  demonstration's true motion transferred with the true demo->live transform of the secondary object, or of
  the object itself when there is none).

Masks: the GT masks (``gt/masks``) when present (the paper used manually verified masks), else the
recording's own masks.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ditto_core.bench.gt import GroundTruth, has_ground_truth, load_ground_truth, with_gt_masks
from ditto_core.bench.make import episode_dirs
from ditto_core.correspondence import CorrespondenceMethod, Correspondences, get_method, parse_spec
from ditto_core.errors import DittoError, InvalidConfig
from ditto_core.mixing import blend_poses, mixing_weights
from ditto_core.recording import MaskKind, Recording
from ditto_core.rigid import fit_rigid_ransac, rotation_angle
from ditto_core.scenes.spec import ObjectSpec
from ditto_core.trajectory import ExtractConfig, extract_trajectory, fill_outside, lift_correspondences, sample_frames

__all__ = ["EvalConfig", "evaluate", "evaluate_rows", "merge_results", "DEFAULT_METHODS"]

Progress = Callable[[float, str], None]
DEFAULT_METHODS: tuple[str, ...] = ("dis", "dis+detect", "xfeat", "xfeat+detect")


@dataclass(frozen=True)
class EvalConfig:
    """Options of :func:`evaluate`."""

    # Correspondence specs for Table I(a) (within a demo) and I(b)/II/warp (between demos).
    within_methods: tuple[str, ...] = DEFAULT_METHODS
    between_methods: tuple[str, ...] = DEFAULT_METHODS
    # Table I(a) modes: "full" (the paper: whole images) and/or "pipeline" (crop + fill outside the masks).
    within_modes: tuple[Literal["full", "pipeline"], ...] = ("full",)
    # The extraction method(s) whose trajectories feed Table II and the GT errors (the pipeline default: dis).
    extract_methods: tuple[str, ...] = ("dis",)
    # Sampled frames T (the paper's 11) and at most this many within-demo pairs per demo (consecutive samples).
    frames: int = 11
    pairs_per_demo: int = 10
    # At most this many live demos per demonstration in Tables I(b)/II (None: all other demos of the task).
    max_live_per_demo: int | None = None
    # Mixing of the object- and secondary-anchored warps (ditto_core.mixing):
    # "normalized" (official code, the warp's default) or "gaussian" (paper).
    mixing: str = "normalized"
    ransac_threshold: float = 0.005
    ransac_iterations: int = 1000
    use_gt_masks: bool = True
    seed: int = 0
    # Only Table I(a) (no extraction, Tables I(b)/II or warp errors): the quick check of a flow change.
    within_only: bool = False

    def __post_init__(self) -> None:
        for s in (*self.within_methods, *self.between_methods, *self.extract_methods):
            parse_spec(s)
        for m in self.within_modes:
            if m not in ("full", "pipeline"):
                raise InvalidConfig(f"unknown within-demo mode {m!r}; valid modes are full, pipeline")
        if self.frames < 2 or self.pairs_per_demo < 1:
            raise InvalidConfig(
                f"frames must be >= 2 and pairs_per_demo >= 1, got {self.frames}, {self.pairs_per_demo}"
            )


@dataclass
class _Episode:
    task: str
    name: str
    path: Path
    rec: Recording
    gt: GroundTruth | None
    frames: list[int]
    rec_start: int = 0  # the hand-free start image (frame 0 of the DITTO layout)
    cache: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    def frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if i not in self.cache:
            self.cache[i] = (self.rec.rgb(i), self.rec.depth(i))
        return self.cache[i]

    def mask(self, kind: MaskKind, i: int) -> np.ndarray | None:
        m = self.rec.mask(kind, i)
        return m if m is not None and m.any() else None


def _inside(mask: np.ndarray, pts: np.ndarray) -> np.ndarray:
    h, w = mask.shape
    u, v = np.rint(pts[:, 0]).astype(np.int64), np.rint(pts[:, 1]).astype(np.int64)
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    out = np.zeros(len(pts), dtype=bool)
    out[ok] = mask[v[ok], u[ok]]
    return out


def _crop_box(mask: np.ndarray, margin: int = 96) -> tuple[int, int, int, int]:
    vs, us = np.nonzero(mask)
    m = max(margin, int(max(us.max() - us.min(), vs.max() - vs.min()) // 2))
    h, w = mask.shape
    return (
        max(0, int(us.min()) - m),
        max(0, int(vs.min()) - m),
        min(w, int(us.max()) + m + 1),
        min(h, int(vs.max()) + m + 1),
    )


def _match(
    method: CorrespondenceMethod, rgb_a: np.ndarray, rgb_b: np.ndarray, mask_a: np.ndarray, mask_b: np.ndarray | None
) -> tuple[Correspondences, float]:
    """Correspondences and the seconds they took; with ``mask_b`` the pipeline's crop + fill mode."""
    t0 = time.perf_counter()
    if mask_b is None:
        c = method(rgb_a, rgb_b, mask_a)
    else:
        a, b = fill_outside(rgb_a, mask_a), fill_outside(rgb_b, mask_b)
        x0, y0, x1, y1 = _crop_box(mask_a)
        c = method(a[y0:y1, x0:x1], b[y0:y1, x0:x1], mask_a[y0:y1, x0:x1])
        off = np.array([x0, y0], dtype=np.float64)
        c = Correspondences(c.points_a + off, c.points_b + off, c.confidence)
    return c, time.perf_counter() - t0


def _fit(
    corr: Correspondences, ep_a: _Episode, fa: int, ep_b: _Episode, fb: int, cfg: EvalConfig
) -> tuple[np.ndarray | None, int]:
    """(T_b_a or None, inliers) of the rigid fit of the lifted correspondences."""
    if len(corr) < 3:
        return None, 0
    pa, pb = lift_correspondences(corr, ep_a.frame(fa)[1], ep_b.frame(fb)[1], ep_a.rec.intrinsics, ep_b.rec.intrinsics)
    if np.count_nonzero(np.isfinite(pa[:, 0])) < 3:
        return None, 0
    try:
        fit = fit_rigid_ransac(
            pa, pb, threshold=cfg.ransac_threshold, max_iterations=cfg.ransac_iterations, seed=cfg.seed
        )
    except DittoError:
        return None, 0
    return fit.T_b_a, int(fit.num_inliers)


def _pose_err(T_est: np.ndarray, T_true: np.ndarray, point: np.ndarray | None = None) -> tuple[float, float]:
    """(rotation angle rad, translation m) between two transforms; with ``point`` the translation error is the
    distance between the two images of that point (a motion's error at the object, not at the camera origin)."""
    r = rotation_angle(T_est[:3, :3] @ T_true[:3, :3].T)
    if point is None:
        return float(r), float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    p = np.append(point, 1.0)
    return float(r), float(np.linalg.norm((T_est @ p - T_true @ p)[:3]))


def _load(path: Path, task: str, cfg: EvalConfig) -> _Episode:
    from ditto_core.io import load_recording

    rec = load_recording(path)
    gt = None
    if has_ground_truth(path):
        gt = load_ground_truth(path)
        if cfg.use_gt_masks:
            rec = with_gt_masks(rec, path)
    frames, _ = sample_frames(rec.num_frames, rec.time_steps, cfg.frames)
    return _Episode(task, path.name, path, rec, gt, frames)


def _within(ep: _Episode, methods: dict[str, CorrespondenceMethod], cfg: EvalConfig) -> list[dict[str, Any]]:
    rows = []
    for k in range(min(cfg.pairs_per_demo, len(ep.frames) - 1)):
        fa, fb = ep.frames[k], ep.frames[k + 1]
        ma, mb = ep.mask(MaskKind.OBJECT, fa), ep.mask(MaskKind.OBJECT, fb)
        if ma is None or mb is None:
            continue
        (ra, _), (rb, _) = ep.frame(fa), ep.frame(fb)
        for spec, method in methods.items():
            for mode in cfg.within_modes:
                c, dt = _match(method, ra, rb, ma, mb if mode == "pipeline" else None)
                inl = int(_inside(mb, c.points_b).sum())
                # A pair without correspondences counts as rate 0 in the mean (the report also gives the mean over
                # pairs with matches and the pooled rate); target_px bounds the inliers the pair can reach.
                rows.append(
                    dict(table="I_a", task=ep.task, episode=ep.name, method=spec, mode=mode, frame_a=fa, frame_b=fb,
                         matches=len(c), inliers=inl, rate=inl / len(c) if len(c) else 0.0, seconds=dt,
                         target_px=int(mb.sum()))
                )  # fmt: skip
    return rows


def _warp(
    traj_poses: np.ndarray, T_obj: np.ndarray, T_sec: np.ndarray | None, mixing: str
) -> tuple[np.ndarray, np.ndarray]:
    """Warped poses (T, 4, 4) and the object weights: paper Sec. III-B (object- then secondary-anchored)."""
    obj = T_obj @ traj_poses
    if T_sec is None:
        return obj, np.ones(len(traj_poses))
    alpha = mixing_weights(len(traj_poses), mixing)
    return blend_poses(obj, T_sec @ traj_poses, alpha), alpha


def _step_changes(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame per-step rotation changes (T-1, 3, 3) and origin displacements (T-1, 3)."""
    dR = np.einsum("tij,tkj->tik", P[1:, :3, :3], P[:-1, :3, :3])
    return dR, P[1:, :3, 3] - P[:-1, :3, 3]


def _extract_gt_rows(ep: _Episode, spec: str, traj_poses: np.ndarray, frames: list[int]) -> list[dict[str, Any]]:
    gt = ep.gt
    assert gt is not None
    rows = []
    c0 = traj_poses[0][:3, 3]
    for k in range(len(frames) - 1):
        fa, fb = frames[k], frames[k + 1]
        M_est = traj_poses[k + 1] @ np.linalg.inv(traj_poses[k])
        r, t = _pose_err(M_est, gt.motion(fa, fb), traj_poses[k][:3, 3])
        C_est = traj_poses[k + 1] @ np.linalg.inv(traj_poses[0])
        rc, tc = _pose_err(C_est, gt.motion(frames[0], fb), c0)
        rows.append(
            dict(table="gt_extract", task=ep.task, episode=ep.name, method=spec, step=k, frame_a=fa, frame_b=fb,
                 rot_step=r, trans_step=t, rot_chain=rc, trans_chain=tc)
        )  # fmt: skip
    return rows


def evaluate_rows(
    data_dir: str | Path,
    config: EvalConfig | None = None,
    *,
    tasks: Sequence[str] | None = None,
    progress: Progress | None = None,
    show_bar: bool = True,
) -> list[dict[str, Any]]:
    """All per-pair / per-step result rows (dicts with a ``table`` key) of the evaluation of ``data_dir``."""
    from tqdm import tqdm

    cfg = config or EvalConfig()
    found = episode_dirs(data_dir, tasks)
    if not found:
        raise InvalidConfig(f"no episodes (directories with rgb/) under {data_dir}")
    within = {s: get_method(s) for s in cfg.within_methods}
    between = {s: get_method(s) for s in cfg.between_methods}
    rows: list[dict[str, Any]] = []
    total = sum(len(v) for v in found.values())
    bar = tqdm(total=total * 2, desc="bench eval", unit="step", disable=not show_bar)
    done = 0
    for task, paths in found.items():
        eps = [_load(p, task, cfg) for p in paths]
        trajs: dict[tuple[str, str], np.ndarray] = {}
        for ep in eps:
            rows += _within(ep, within, cfg)
            for spec in () if cfg.within_only else cfg.extract_methods:
                t0 = time.perf_counter()
                try:
                    traj = extract_trajectory(
                        ep.rec, ExtractConfig(frames=cfg.frames, method=spec, on_failure="identity", seed=cfg.seed)
                    )
                except DittoError as exc:
                    rows.append(
                        dict(table="extract", task=task, episode=ep.name, method=spec, ok=False, error=str(exc))
                    )
                    continue
                P = traj.poses()
                trajs[(ep.name, spec)] = P
                rows.append(
                    dict(table="extract", task=task, episode=ep.name, method=spec, ok=True,
                         seconds=time.perf_counter() - t0, weak_steps=sum(s.weak for s in traj.steps),
                         inliers=float(np.mean(traj.inliers)))
                )  # fmt: skip
                if ep.gt is not None:
                    rows += _extract_gt_rows(ep, spec, P, traj.frames)
            done += 1
            bar.update(1)
            if progress:
                progress(done / (2 * total), f"{task}/{ep.name}: within-demo")
        for i, demo in enumerate(eps):
            lives = [] if cfg.within_only else [e for j, e in enumerate(eps) if j != i]
            if cfg.max_live_per_demo is not None:
                lives = lives[: cfg.max_live_per_demo]
            for live in lives:
                rows += _between(demo, live, between, trajs, cfg)
            done += 1
            bar.update(1)
            if progress:
                progress(done / (2 * total), f"{task}/{demo.name}: between demos")
    bar.close()
    return rows


def _between(
    demo: _Episode,
    live: _Episode,
    methods: dict[str, CorrespondenceMethod],
    trajs: dict[tuple[str, str], np.ndarray],
    cfg: EvalConfig,
) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    s0, l0 = demo.rec_start, live.rec_start
    (ra, _), (rb, _) = demo.frame(s0), live.frame(l0)
    for spec, method in methods.items():
        T: dict[str, np.ndarray | None] = {}
        for kind in (MaskKind.OBJECT, MaskKind.SECONDARY):
            ma, mb = demo.mask(kind, s0), live.mask(kind, l0)
            if ma is None:
                continue
            c, dt = _match(method, ra, rb, ma, None)
            inl = int(_inside(mb, c.points_b).sum()) if mb is not None else 0
            T_rel, n_fit = _fit(c, demo, s0, live, l0, cfg)
            T[kind.value] = T_rel
            row = dict(table="I_b", task=demo.task, demo=demo.name, live=live.name, method=spec, kind=kind.value,
                       matches=len(c), inliers=inl, rate=inl / len(c) if len(c) else 0.0, seconds=dt,
                       fit_inliers=n_fit, fit_ok=T_rel is not None)  # fmt: skip
            if demo.gt is not None and live.gt is not None:
                true = _true_rel(demo.gt, live.gt, kind, s0, l0)
                if true is not None and T_rel is not None:
                    c_pt = _centroid(demo, kind, s0)
                    row["rot_err"], row["trans_err"] = _pose_err(T_rel, true, c_pt)
            rows.append(row)
        T_obj = T.get("object")
        for xspec in cfg.extract_methods:
            P_demo, P_live = trajs.get((demo.name, xspec)), trajs.get((live.name, xspec))
            if P_demo is None:
                continue
            base = dict(task=demo.task, demo=demo.name, live=live.name, method=spec, extract=xspec)
            if T_obj is None:
                rows.append(dict(table="II", ok=False, **base))
                continue
            W, _ = _warp(P_demo, T_obj, T.get("secondary"), cfg.mixing)
            if P_live is not None and len(P_live) == len(W):
                dRw, dpw = _step_changes(W)
                dRp, dpp = _step_changes(P_live)
                rot = [rotation_angle(a @ b.T) for a, b in zip(dRw, dRp, strict=True)]
                trans = np.linalg.norm(dpw - dpp, axis=1)
                rows.append(dict(table="II", ok=True, rot=float(np.mean(rot)), trans=float(np.mean(trans)), **base))
            if demo.gt is not None and live.gt is not None:
                rows.append(dict(table="gt_warp", **base, **_warp_errors(demo, live, P_demo, W)))
    return rows


def _centroid(ep: _Episode, kind: MaskKind, frame: int) -> np.ndarray | None:
    from ditto_core.camera import lift_depth

    m = ep.mask(kind, frame)
    if m is None:
        return None
    pts, _ = lift_depth(ep.frame(frame)[1], ep.rec.intrinsics, m)
    return pts.mean(axis=0) if len(pts) else None


def _true_rel(demo: GroundTruth, live: GroundTruth, kind: MaskKind, fd: int, fl: int) -> np.ndarray | None:
    if kind == MaskKind.OBJECT:
        return live.T_cam_object[fl] @ np.linalg.inv(demo.T_cam_object[fd])
    if demo.T_cam_secondary is None or live.T_cam_secondary is None:
        return None
    return live.T_cam_secondary[fl] @ np.linalg.inv(demo.T_cam_secondary[fd])


def _warp_errors(demo: _Episode, live: _Episode, P_demo: np.ndarray, W: np.ndarray) -> dict[str, float]:
    """Start/end pose errors of the warped trajectory against the truth (see the module docstring)."""
    gd, gl = demo.gt, live.gt
    assert gd is not None and gl is not None
    s0, l0 = demo.rec_start, live.rec_start
    rel_obj = _true_rel(gd, gl, MaskKind.OBJECT, s0, l0)
    rel_sec = _true_rel(gd, gl, MaskKind.SECONDARY, s0, l0)
    assert rel_obj is not None
    f0, f1 = demo.frames[0], demo.frames[-1]
    # F, the trajectory's object frame, is P_demo[0] at f0; at the start image it is motion(f0 -> s0) @ P_demo[0].
    # A body's turn about its own vertical axis that maps its shape onto itself (a ball, a bowl, a box's half
    # turn) cannot be observed and changes nothing physically: each error is the smallest over those turns.
    obj, sec = _bodies(live.path)
    T_lo = gl.T_cam_object[l0]
    turns_o = [S @ np.linalg.inv(T_lo) for S in obj.symmetric_poses(T_lo)] if obj is not None else [np.eye(4)]
    starts = [U @ rel_obj @ gd.motion(f0, s0) @ P_demo[0] for U in turns_o]
    rs, ts = _closest_pose_err(W[0], np.asarray(starts))
    if rel_sec is not None and gl.T_cam_secondary is not None:
        T_ls = gl.T_cam_secondary[l0]
        turns_s = [S @ np.linalg.inv(T_ls) for S in sec.symmetric_poses(T_ls)] if sec is not None else [np.eye(4)]
        anchors = [U @ rel_sec for U in turns_s]
    else:
        anchors = [U @ rel_obj for U in turns_o]
    ends = [A @ gd.motion(f0, f1) @ P_demo[0] for A in anchors]
    if obj is not None:
        # the same holds for the object's own turns at its true end pose (a roll stood up, spun about its axis)
        spun = []
        for A, E in zip(anchors, ends, strict=True):
            T_end = A @ gd.T_cam_object[f1]
            spun += [S @ np.linalg.inv(T_end) @ E for S in obj.symmetric_poses(T_end)]
        ends = spun
    re, te = _closest_pose_err(W[-1], np.asarray(ends))
    return dict(rot_start=rs, trans_start=ts, rot_end=re, trans_end=te, ok=True)


def _closest_pose_err(T_est: np.ndarray, T_candidates: np.ndarray) -> tuple[float, float]:
    """(rotation rad, translation m) of ``T_est`` (4, 4) to the nearest of ``T_candidates`` (K, 4, 4), nearest by
    translation / 1 cm + rotation / 0.05 rad (the target's units), vectorised over the K candidates."""
    R = T_est[None, :3, :3] @ np.transpose(T_candidates[:, :3, :3], (0, 2, 1))
    cos = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    t = np.linalg.norm(T_candidates[:, :3, 3] - T_est[:3, 3], axis=1)
    k = int(np.argmin(t / 0.01 + np.arccos(cos) / 0.05))
    return _pose_err(T_est, T_candidates[k])


@functools.lru_cache(maxsize=256)
def _bodies(episode_dir: Path) -> tuple[ObjectSpec | None, ObjectSpec | None]:
    """The manipulated and the secondary body of an episode's scene (``gt/scene.json``), None without one."""
    from ditto_core.scenes import load_scene_file

    path = Path(episode_dir) / "gt" / "scene.json"
    if not path.is_file():
        return None, None
    spec = load_scene_file(path)
    return spec.manipulated, spec.secondary


def evaluate(
    data_dir: str | Path,
    out_dir: str | Path,
    config: EvalConfig | None = None,
    *,
    tasks: Sequence[str] | None = None,
    progress: Progress | None = None,
    show_bar: bool = True,
) -> Path:
    """Run the evaluation and write ``results.json``, ``results.md`` and PNG plots into ``out_dir``."""
    from ditto_core.bench.report import summarize, write_markdown, write_plots

    cfg = config or EvalConfig()
    t0 = time.perf_counter()
    rows = evaluate_rows(data_dir, cfg, tasks=tasks, progress=progress, show_bar=show_bar)
    seconds = time.perf_counter() - t0
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(rows, cfg)
    meta = {"data_dir": str(data_dir), "config": asdict(cfg), "seconds": round(seconds, 2)}
    (out / "results.json").write_text(
        json.dumps({"meta": meta, "summary": summary, "rows": rows}, indent=1, default=float)
    )
    write_markdown(out / "results.md", summary, meta)
    write_plots(out, rows, cfg)
    return out


def merge_results(result_dirs: Sequence[str | Path], out_dir: str | Path) -> Path:
    """Merge the ``results.json`` of several runs (e.g. one per task, run in parallel) into one report.

    The runs must share a configuration; the rows are concatenated and summarized again.
    """
    from ditto_core.bench.report import summarize, write_markdown, write_plots

    rows: list[dict[str, Any]] = []
    metas = []
    for d in result_dirs:
        doc = json.loads((Path(d) / "results.json").read_text())
        rows += doc["rows"]
        metas.append(doc["meta"])
    if not metas:
        raise InvalidConfig("no result directories to merge")
    configs = {json.dumps(m["config"], sort_keys=True) for m in metas}
    if len(configs) != 1:
        raise InvalidConfig("the runs to merge were made with different configurations")
    cfg = metas[0]["config"]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(rows, cfg)
    meta = {
        "data_dir": ", ".join(sorted({m["data_dir"] for m in metas})),
        "config": cfg,
        "seconds": round(sum(m["seconds"] for m in metas), 2),
        "merged_from": [str(d) for d in result_dirs],
    }
    doc = {"meta": meta, "summary": summary, "rows": rows}
    (out / "results.json").write_text(json.dumps(doc, indent=1, default=float))
    write_markdown(out / "results.md", summary, meta)
    write_plots(out, rows, cfg)
    return out
