"""The execution loop: a WARPED trajectory and a live scene -> grasp, IK, simulated execution, outcome.

No ground truth enters the loop. Its inputs are the live RGB-D frame, the WARPED document (computed
by :func:`ditto_core.warp.warp_trajectory` from the demonstration and that frame, the API's code path),
the arm's kinematics and the camera's pose in the arm base frame (hand-eye calibration):

1. object mask: the table plane and the segments standing on it (:mod:`ditto_core.segment.tabletop`);
   the segment under the warped object centre (``T_cam_object[0]``), cut to a ball around it and to
   the re-detection box when the warp reports one; given the demonstration's start frame and object mask
   (:func:`demo_object_view`), only the points the moved demonstration object supports (a drawer without
   its carcass, an object without the container it touches);
2. grasps: antipodal sampler on that object cloud, collision-checked against the whole live cloud,
   ranked by distance to the warped hand position (paper Sec. III-C);
3. reachability and motion: the first ranked grasp whose pre-grasp, grasp and every waypoint of
   ``T_base_ee(t) = T_base_cam T_cam_object(t) T_object_ee`` have continuous IK solutions;
4. execution in MuJoCo with position control, then the task check (:mod:`ditto_core.sim.success`,
   the only place that reads the simulator's state).
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ditto_core.camera import lift_depth, project_points
from ditto_core.documents import (
    GraspCandidate,
    JointWaypoint,
    PhaseOutcome,
    RunDocument,
    RunPhases,
    WarpedDocument,
    as_nested,
)
from ditto_core.errors import DittoError, NoReachableGrasp, SegmentationFailed
from ditto_core.robot.grasp import (
    FreeSpace,
    Grasp,
    GraspConfig,
    rank_grasps,
    sample_antipodal_grasps,
    voxel_downsample,
)
from ditto_core.robot.panda import ARM_JOINTS, FINGER_JOINTS, Q_HOME, PandaKinematics
from ditto_core.robot.plan import MotionPlan, PlanConfig, plan_motion
from ditto_core.sim.execute import ExecConfig, execute_plan
from ditto_core.sim.live import Q_UNFOLD, LiveScene
from ditto_core.sim.render import Renderer
from ditto_core.sim.scene import VIEWER_CAMERA
from ditto_core.sim.success import TaskMonitor
from ditto_core.sim.video import write_mp4

__all__ = ["RunConfig", "run_on_robot", "live_object_mask", "DemoView", "demo_object_view", "demo_labels", "kinematics"]

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class RunConfig:
    grasp: GraspConfig = field(default_factory=GraspConfig)
    plan: PlanConfig = field(default_factory=PlanConfig)
    execute: ExecConfig = field(default_factory=ExecConfig)
    object_radius: float = 0.15  # metres around the warped object centre kept in the object mask
    scene_max_depth: float = 2.0  # metres: farther points are ignored for collisions
    video: bool = True
    video_size: tuple[int, int] = (512, 384)  # multiples of 16 (H.264 macro blocks)
    min_inliers_warn: int = 12  # fewer object inliers in the warp: a warning in the RUN document
    max_trajectory_samples: int = 200  # joint path samples kept in the RUN document (for the viewer)
    max_grasp_candidates: int = 20  # ranked grasps kept in the RUN document (plus the chosen one)
    demo_margin: float = 0.01  # metres: a live point this close to the demo's surface was seen there


@functools.lru_cache(maxsize=1)
def kinematics() -> PandaKinematics:
    """The Pinocchio model of the arm (built once per process)."""
    return PandaKinematics()


def _grow_3d(
    depth: np.ndarray, K: object, seed: np.ndarray, above: np.ndarray, centre: np.ndarray, *, radius: float, link: float
) -> np.ndarray:
    """``seed`` (H, W) grown over the ``above``-table pixels whose 3D points lie within ``link`` metres of it
    (and within ``radius`` of ``centre``).

    The image-space components of the tabletop segmentation split a part that stands off its body at a
    depth edge (a drawer's bar handle in front of the panel, held by two thin standoffs): in 3D the
    parts touch, so they are one rigid object and belong to the grasp's object cloud.
    """
    from scipy.spatial import cKDTree

    cand = above & ~seed
    pc, pixc = lift_depth(depth, K, cand)  # type: ignore[arg-type]
    ps, _ = lift_depth(depth, K, seed)  # type: ignore[arg-type]
    near = np.linalg.norm(pc - centre, axis=1) < radius
    pc, pixc = pc[near], pixc[near]
    if len(pc) == 0 or len(ps) == 0:
        return seed
    out = seed.copy()
    added = np.zeros(len(pc), dtype=bool)
    tree_c = cKDTree(pc)
    front = ps[np.linalg.norm(ps - centre, axis=1) < radius + link]
    for _ in range(50):  # breadth-first over link-sized shells
        if len(front) == 0:
            break
        hits = {j for lst in tree_c.query_ball_point(front, link) for j in lst}
        new = np.array(sorted(j for j in hits if not added[j]), dtype=np.int64)
        if len(new) == 0:
            break
        added[new] = True
        front = pc[new]
    out[pixc[added, 1], pixc[added, 0]] = True
    return out


@dataclass(frozen=True)
class DemoView:
    """The demonstration's start frame as the robot uses it: (H, W) depth in metres, the (H, W) bool
    object mask, the intrinsics."""

    depth: np.ndarray
    mask: np.ndarray
    K: Any


def demo_object_view(
    recording: Any, traj: Any, *, free_margin: float = 0.015, min_motion: float = 0.03
) -> DemoView | None:
    """The demonstration's start frame with its object mask, less the pixels that do not move with the object.

    A segmented demo mask can hold more than the object (a drawer segmented together with its carcass):
    each mask point is moved by the object's motion from the first to the last TRAJ pose and checked
    against the depth of that last frame; a point that lands in space observed to be free
    (``free_margin`` metres in front of the observed surface) did not move with the object and leaves the
    mask. Points hidden in the last frame (behind the hand) stay. Skipped when the motion moves the
    points less than ``min_motion``. None when the demonstration has no object mask in the start frame.
    """
    from ditto_core.recording import MaskKind

    frame = int(traj.start_frame)
    m = recording.mask(MaskKind.OBJECT, frame)
    if m is None or not np.any(m):
        return None
    K = recording.intrinsics
    depth = np.asarray(recording.depth(frame), dtype=np.float64)
    mask = np.asarray(m, dtype=bool) & np.isfinite(depth) & (depth > 0)
    pts, pix = lift_depth(depth, K, mask)
    if len(pts) < 30:
        return None
    P = traj.poses()
    moved = _transform(P[-1] @ np.linalg.inv(P[0]), pts)
    if float(np.median(np.linalg.norm(moved - pts, axis=1))) >= min_motion:
        free = _in_free_space(
            moved, np.asarray(recording.depth(int(traj.frames[-1])), dtype=np.float64), K, free_margin
        )
        if (~free).sum() >= 30:
            mask = mask.copy()
            mask[pix[free, 1], pix[free, 0]] = False
    return DemoView(depth=depth, mask=mask, K=K)


def _project(p: np.ndarray, K: Any, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel columns, rows (int) and an inside-the-image flag of (N, 3) camera-frame points."""
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(K.fx * p[:, 0] / z + K.cx)
        v = np.round(K.fy * p[:, 1] / z + K.cy)
    inside = (z > 0) & np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < shape[1]) & (v >= 0) & (v < shape[0])
    return np.where(inside, u, 0).astype(int), np.where(inside, v, 0).astype(int), inside


def _in_free_space(p: np.ndarray, depth: np.ndarray, K: Any, margin: float) -> np.ndarray:
    """(N,) bool: the points lie more than ``margin`` in front of the surface ``depth`` observes."""
    u, v, inside = _project(p, K, depth.shape)
    d = depth[v, u]
    return inside & np.isfinite(d) & (d > 0) & (p[:, 2] < d - margin)


def demo_labels(points: np.ndarray, view: DemoView, T_live_demo: np.ndarray, *, margin: float = 0.01) -> np.ndarray:
    """(N,) int8 for (N, 3) live-camera points: 1 where the demonstration saw the object there (the point moved
    into the demo frame by ``T_live_demo``^-1 lies on the demo's surface inside its object mask), -1 where it
    saw something else or free space, 0 where it could not see (hidden behind the observed surface, outside
    the image, no depth). The object mask is widened by 3 pixels so silhouette pixels are not 'something else'.
    """
    from scipy.ndimage import binary_dilation

    q = _transform(np.linalg.inv(np.asarray(T_live_demo, dtype=np.float64)), np.asarray(points, dtype=np.float64))
    u, v, inside = _project(q, view.K, view.depth.shape)
    d = view.depth[v, u]
    seen = inside & np.isfinite(d) & (d > 0)
    wide = binary_dilation(view.mask, iterations=3)[v, u]
    on = seen & (np.abs(q[:, 2] - d) <= margin)
    free = seen & (q[:, 2] < d - margin)
    out = np.zeros(len(q), dtype=np.int8)
    out[on & view.mask[v, u]] = 1
    out[(on | free) & ~wide] = -1
    return out


def _grow_labelled(points: np.ndarray, labels: np.ndarray, link: float) -> np.ndarray:
    """(N,) bool: the points reached from the label-1 points by ``link``-metre steps over points not labelled -1."""
    from scipy.spatial import cKDTree

    ok = labels >= 0
    idx = np.nonzero(ok)[0]
    tree = cKDTree(points[idx])
    added = np.zeros(len(idx), dtype=bool)
    added[labels[idx] == 1] = True
    front = points[idx[added]]
    for _ in range(300):
        if len(front) == 0:
            break
        hits = {j for lst in tree.query_ball_point(front, link) for j in lst}
        new = np.array(sorted(j for j in hits if not added[j]), dtype=np.int64)
        if len(new) == 0:
            break
        added[new] = True
        front = points[idx[new]]
    out = np.zeros(len(points), dtype=bool)
    out[idx[added]] = True
    return out


def live_object_mask(
    depth: np.ndarray,
    K: object,
    warped: WarpedDocument,
    *,
    radius: float = 0.15,
    link: float = 0.01,
    demo: DemoView | None = None,
    demo_margin: float = 0.01,
) -> np.ndarray:
    """(H, W) bool mask of the manipulated object in the live frame, from the warp and the live depth only.

    The tabletop segment under the warped object centre, grown in 3D over points above the table that
    touch it (``link`` metres) within ``radius`` of the centre.

    ``demo``: the demonstration's start frame and object mask (:func:`demo_object_view`). Each mask point is
    moved into the demo frame by the warp's ``T_live_demo_object`` and labelled by what the demonstration saw
    there (:func:`demo_labels`); the mask keeps the points connected to demo-object points without crossing
    points the demonstration saw as something else (a drawer's carcass, the container the object
    touches), and the points the demonstration could not see (the object's far side) when they connect.

    Raises :class:`SegmentationFailed` when nothing stands on the table near the warped object centre.
    """
    from ditto_core.segment.tabletop import TabletopConfig, segment_tabletop

    c = np.asarray(warped.T_cam_object[0], dtype=np.float64)[:3, 3]
    uv = project_points(c[None], K)[0]  # type: ignore[arg-type]
    tab = segment_tabletop(depth, K, TabletopConfig(min_area=1e-4))  # type: ignore[arg-type]
    seg = tab.segment_at(float(uv[0]), float(uv[1]), radius=25) if np.all(np.isfinite(uv)) else None
    base = seg.mask if seg is not None else tab.above
    if seg is not None:
        base = _grow_3d(depth, K, base, tab.above, c, radius=radius, link=link)
    pts, pix = lift_depth(depth, K, base)  # type: ignore[arg-type]
    keep = np.linalg.norm(pts - c, axis=1) < radius
    if warped.object_box_live is not None:
        x0, y0, x1, y1 = warped.object_box_live
        m = 12  # pixels of slack around the re-detection box
        keep &= (pix[:, 0] >= x0 - m) & (pix[:, 0] <= x1 + m) & (pix[:, 1] >= y0 - m) & (pix[:, 1] <= y1 + m)
    mask = np.zeros(depth.shape, dtype=bool)
    mask[pix[keep, 1], pix[keep, 0]] = True
    if demo is not None and keep.sum() >= 30:
        kp, kpix = pts[keep], pix[keep]
        labels = demo_labels(kp, demo, np.asarray(warped.T_live_demo_object), margin=demo_margin)
        if (labels == 1).sum() >= 30:
            sel = _grow_labelled(kp, labels, link=0.006)
            if sel.sum() >= 30:
                mask = np.zeros(depth.shape, dtype=bool)
                mask[kpix[sel, 1], kpix[sel, 0]] = True
    if mask.sum() < 30:
        raise SegmentationFailed(
            f"no object found on the table within {radius * 100:.0f} cm of the warped object centre "
            f"({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m (camera frame)"
        )
    return mask


def max_tilt_deg(T_base_object: np.ndarray) -> float:
    """Largest angle (deg) between the object's first and any later up direction, (T, 4, 4) poses in a +z-up frame:
    how far the trajectory tilts it (a pour ~75-165 deg; carrying or turning it about the vertical ~0)."""
    R = np.asarray(T_base_object)[:, :3, :3]
    up0 = R[0].T @ np.array([0.0, 0.0, 1.0])  # the world's up in the object's first frame
    c = np.einsum("tij,j->ti", R, up0)[:, 2]  # that direction carried by the object, its z in the world
    return float(np.degrees(np.arccos(np.clip(c.min(), -1.0, 1.0))))


def _transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def _subsample_path(samples: list[tuple[float, np.ndarray, float]], n_max: int) -> list[JointWaypoint]:
    """At most ``n_max`` evenly spaced samples (the first and the last kept) as RUN document waypoints."""
    if not samples:
        return []
    idx = np.unique(np.linspace(0, len(samples) - 1, min(len(samples), max(n_max, 2))).round().astype(int))
    return [
        JointWaypoint(t=float(samples[i][0]), q=[float(x) for x in samples[i][1]], gripper=float(samples[i][2]))
        for i in idx
    ]


def _candidates(
    ranked: list[Grasp], T_cam_base: np.ndarray, hand_b: np.ndarray | None, chosen: int | None, n_max: int
) -> list[GraspCandidate]:
    """The first ``n_max`` ranked grasps (and the chosen one when ranked later), live camera frame."""
    keep = list(range(min(n_max, len(ranked))))
    if chosen is not None and chosen >= len(keep) and chosen < len(ranked):
        keep.append(chosen)
    out = []
    for i in keep:
        g = ranked[i]
        T = np.asarray(g.T_frame_tcp, dtype=np.float64)
        out.append(
            GraspCandidate(
                T_cam_ee=as_nested(T_cam_base @ T),
                distance=None if hand_b is None else float(np.linalg.norm(T[:3, 3] - hand_b)),
                quality=float(g.quality),
                width=float(g.width),
                rank=i,
            )
        )
    return out


def run_on_robot(
    warped: WarpedDocument,
    scene: LiveScene,
    *,
    out_dir: str | Path,
    progress: Progress | None = None,
    config: RunConfig | None = None,
    demo: DemoView | None = None,
) -> RunDocument:
    """Execute ``warped`` in ``scene`` on the simulated Panda; writes ``out_dir/result.json`` and ``run.mp4``.

    ``demo``: the demonstration's start frame and object mask (:func:`demo_object_view`), used to tell the
    object from what touches it in the live frame (:func:`live_object_mask`).

    Returns the RUN document (also when a phase fails: failures are outcomes, not exceptions).
    """
    cfg = config or RunConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    metrics: dict[str, float] = {}
    warnings: list[str] = list(warped.warnings)

    def report(f: float, s: str) -> None:
        if progress is not None:
            progress(float(min(max(f, 0.0), 1.0)), s)

    na = PhaseOutcome(ok=False, reason="not attempted")
    warp_phase = PhaseOutcome(ok=True)
    inl = warped.object_match.get("inliers")
    if inl is not None and inl < cfg.min_inliers_warn:
        warnings.append(f"the warp rests on only {inl:.0f} object inliers")

    T_cb = np.linalg.inv(scene.T_base_cam)
    T_cb[3] = [0.0, 0.0, 0.0, 1.0]
    ranked: list[Grasp] = []
    hand_b: np.ndarray | None = None
    path: list[tuple[float, np.ndarray, float]] = []  # (sim time, arm q, finger opening) at the video rate

    def finish(
        grasp: PhaseOutcome, motion: PhaseOutcome, task: PhaseOutcome, plan: MotionPlan | None, video: str | None
    ) -> RunDocument:
        chosen = None if plan is None else plan.grasp_index
        doc = RunDocument(
            task=scene.task,
            seed=scene.seed,
            success=task.ok,
            phases=RunPhases(warp=warp_phase, grasp=grasp, motion=motion, task=task),
            metrics=metrics,
            grasp=None
            if plan is None
            else {
                "T_base_ee": as_nested(plan.grasp_T_base_ee),
                "T_cam_ee": as_nested(T_cb @ plan.grasp_T_base_ee),
                "width": plan.grasp_width,
                "opening": plan.grasp_opening,
                "rank": float(plan.grasp_index),
            },
            video=video,
            warnings=warnings,
            timings=timings,
            T_cam_base=as_nested(T_cb),
            joint_trajectory=_subsample_path(path, cfg.max_trajectory_samples),
            grasp_candidates=_candidates(ranked, T_cb, hand_b, chosen, cfg.max_grasp_candidates),
        )
        (out / "result.json").write_text(json.dumps(doc.model_dump(mode="json"), indent=1))
        return doc

    # 1-2. perception and grasps (live observation only)
    report(0.02, "object mask")
    t0, c0 = time.perf_counter(), time.process_time()
    rec = scene.recording
    K = rec.intrinsics
    depth = rec.depth(0)
    T_bc = scene.T_base_cam
    try:
        mask = live_object_mask(depth, K, warped, radius=cfg.object_radius, demo=demo, demo_margin=cfg.demo_margin)
        obj_cam, _ = lift_depth(depth, K, mask)
        scene_cam, _ = lift_depth(depth, K, np.isfinite(depth) & (depth < cfg.scene_max_depth))
        obj_b = _transform(T_bc, obj_cam)
        scene_b = _transform(T_bc, scene_cam)
        static_cam, _ = lift_depth(depth, K, np.isfinite(depth) & (depth < cfg.scene_max_depth) & ~mask)
        obstacles_b = voxel_downsample(_transform(T_bc, static_cam), 0.005)
        report(0.06, "grasp candidates")
        free = FreeSpace(depth, K, T_bc)
        # edge contacts resist no torque about the grasp axis: they are dropped where the warped trajectory
        # tilts the object (a pour), kept for carrying it upright (a box's top edge holds it)
        tilt = max_tilt_deg(np.einsum("ij,tjk->tik", T_bc, warped.poses()))
        metrics["object_tilt_deg"] = tilt
        gcfg = cfg.grasp if tilt >= cfg.grasp.edge_tilt_deg else replace(cfg.grasp, reject_seen_edges=False)
        grasps = sample_antipodal_grasps(obj_b, scene_b, viewpoint=T_bc[:3, 3], config=gcfg, free_space=free)
        hand_b = None if warped.hand_cam is None else _transform(T_bc, np.asarray(warped.hand_cam)[None])[0]
        ranked = rank_grasps(grasps, hand_position=hand_b, config=cfg.grasp)
    except DittoError as exc:
        timings["grasp"] = time.perf_counter() - t0
        return finish(PhaseOutcome(ok=False, reason=str(exc)), na, na, None, None)
    timings["grasp"] = time.perf_counter() - t0
    timings["grasp_cpu"] = time.process_time() - c0
    metrics["grasp_candidates"] = float(len(grasps))
    metrics["object_points"] = float(len(obj_b))

    # 3. reachability + motion plan
    report(0.12, "IK and motion plan")
    t0, c0 = time.perf_counter(), time.process_time()
    T_bo = np.einsum("ij,tjk->tik", T_bc, warped.poses())
    try:
        plan = plan_motion(
            kinematics(),
            [g.T_frame_tcp for g in ranked],
            grasp_widths=[g.width for g in ranked],
            grasp_openings=[g.opening for g in ranked],
            T_base_object=T_bo,
            q_start=scene.sim.q_start,
            q_via=np.stack([Q_UNFOLD, Q_HOME]),
            config=cfg.plan,
            obstacles=obstacles_b,
        )
    except NoReachableGrasp as exc:
        timings["plan"] = time.perf_counter() - t0
        return finish(PhaseOutcome(ok=False, reason=str(exc)), na, na, None, None)
    timings["plan"] = time.perf_counter() - t0
    timings["plan_cpu"] = time.process_time() - c0
    metrics["grasps_tried"] = float(plan.tried)
    metrics["grasp_rank"] = float(plan.grasp_index)
    if hand_b is not None:
        metrics["grasp_hand_distance_m"] = float(np.linalg.norm(plan.grasp_T_base_ee[:3, 3] - hand_b))
    metrics["trajectory_waypoints"] = float(len(plan.ee_path))
    metrics["joint_limit_margin_rad"] = plan.joint_margin
    metrics["grasp_opening_m"] = plan.grasp_opening
    if plan.drop_height > 0:
        metrics["release_drop_m"] = plan.drop_height
        warnings.append(f"released {plan.drop_height * 100:.1f} cm above the goal: the palm would hit the scene lower")

    # 4. execution
    report(0.2, "simulating")
    import mujoco

    model, data = scene.sim.compile()
    monitor = TaskMonitor(scene.spec)
    frames: list[np.ndarray] = []
    renderer = Renderer(model, *cfg.video_size) if cfg.video else None

    m_: Any = model
    d_: Any = data
    arm_adr = [m_.jnt_qposadr[mujoco.mj_name2id(m_, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ARM_JOINTS]
    fin_adr = [m_.jnt_qposadr[mujoco.mj_name2id(m_, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in FINGER_JOINTS]

    def on_frame() -> None:
        path.append((float(d_.time), np.array(d_.qpos[arm_adr]), float(np.sum(d_.qpos[fin_adr]))))
        monitor.update(model, data)
        if renderer is not None:
            frames.append(renderer.rgb(data, VIEWER_CAMERA))

    obj_body = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, scene.spec.manipulated.name)}
    t0 = time.perf_counter()
    try:
        res = execute_plan(
            model,
            data,
            plan,
            object_bodies=obj_body,
            config=cfg.execute,
            frame_cb=on_frame,
            progress=lambda f, s: report(0.2 + 0.7 * f, s),
        )
    finally:
        if renderer is not None:
            renderer.close()
    timings["simulate"] = time.perf_counter() - t0
    metrics["sim_time_s"] = res.sim_time
    metrics["physics_cpu_s"] = res.wall_time_physics
    metrics["render_wall_s"] = res.wall_time_render
    metrics["real_time_factor"] = res.sim_time / max(res.wall_time_physics, 1e-9)
    metrics["max_tracking_error_rad"] = res.max_tracking_error
    metrics["finger_gap_m"] = res.finger_gap
    if res.grasp_contacts:
        warnings.append("finger contacts at the grasp: " + ", ".join(res.grasp_contacts))
    video = None
    if frames:
        report(0.93, "writing video")
        write_mp4(frames, out / "run.mp4", fps=cfg.execute.video_fps)
        video = "run.mp4"
    grasp_phase = PhaseOutcome(ok=res.grasp_ok, reason=res.grasp_reason)
    if not res.grasp_ok:
        if res.grasp_reason == "not attempted":  # blocked before reaching the object
            return finish(grasp_phase, PhaseOutcome(ok=False, reason=res.motion_reason), na, plan, video)
        return finish(grasp_phase, na, na, plan, video)
    motion_phase = PhaseOutcome(ok=res.motion_ok, reason=res.motion_reason)
    outcome = monitor.outcome(model, data)
    metrics.update(outcome.metrics)
    task_phase = PhaseOutcome(ok=outcome.ok, reason=outcome.reason)
    report(1.0, "done")
    return finish(grasp_phase, motion_phase, task_phase, plan, video)
