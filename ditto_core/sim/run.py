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

from ditto_core.camera import lift_depth
from ditto_core.documents import (
    GraspCandidate,
    JointWaypoint,
    PhaseOutcome,
    RunDocument,
    RunPhases,
    WarpedDocument,
    as_nested,
)
from ditto_core.errors import DittoError, NoReachableGrasp
from ditto_core.robot.grasp import (
    FreeSpace,
    Grasp,
    GraspConfig,
    closing_line_offset,
    mass_centre_estimate,
    rank_grasps,
    sample_antipodal_grasps,
    voxel_downsample,
)
from ditto_core.robot.panda import ARM_JOINTS, FINGER_JOINTS, Q_HOME, PandaKinematics
from ditto_core.robot.plan import MotionPlan, PlanConfig, plan_motion
from ditto_core.sim.execute import ExecConfig, execute_plan
from ditto_core.sim.live import Q_UNFOLD, LiveScene
from ditto_core.sim.object_motion import max_lift, max_tilt_deg
from ditto_core.sim.perceive import DemoView, demo_labels, demo_object_view, live_object_mask
from ditto_core.sim.regrasp import execute_with_regrasps
from ditto_core.sim.render import Renderer
from ditto_core.sim.scene import VIEWER_CAMERA
from ditto_core.sim.success import TaskMonitor
from ditto_core.sim.video import write_mp4

__all__ = [
    "RunConfig",
    "run_on_robot",
    "live_object_mask",
    "DemoView",
    "demo_object_view",
    "demo_labels",
    "kinematics",
    "max_tilt_deg",
]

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
    # the ranking's mass-centre term (GraspConfig.rank_centre_weight) applies where the warped trajectory lifts the
    # object at least this high (the grasp carries its weight; a door or a drawer hangs on its joint)
    lift_min: float = 0.02
    max_regrasps: int = 2  # grasps given up at the close (missed, edge or corner pinch) replaced by the next ranked


@functools.lru_cache(maxsize=1)
def kinematics() -> PandaKinematics:
    """The Pinocchio model of the arm (built once per process)."""
    return PandaKinematics()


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
        lift = max_lift(np.einsum("ij,tjk->tik", T_bc, warped.poses()))
        metrics["object_lift_m"] = lift
        centre = mass_centre_estimate(obj_b) if lift >= cfg.lift_min else None
        ranked = rank_grasps(grasps, hand_position=hand_b, config=cfg.grasp, centre=centre)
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

    def plan_from(first: int, q_start: np.ndarray, q_via: np.ndarray) -> MotionPlan:
        rest = ranked[first:]
        return plan_motion(
            kinematics(),
            [g.T_frame_tcp for g in rest],
            grasp_widths=[g.width for g in rest],
            grasp_openings=[g.opening for g in rest],
            T_base_object=T_bo,
            q_start=q_start,
            q_via=q_via,
            config=cfg.plan,
            obstacles=obstacles_b,
        )

    try:
        plan = plan_from(0, scene.sim.q_start, np.stack([Q_UNFOLD, Q_HOME]))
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

    def execute(p: MotionPlan) -> Any:
        return execute_plan(
            model,
            data,
            p,
            object_bodies=obj_body,
            config=cfg.execute,
            frame_cb=on_frame,
            progress=lambda f, s: report(0.2 + 0.7 * f, s),
        )

    try:
        # a re-grasp plans from where the arm backed out to, via the home posture (above the scene)
        att = execute_with_regrasps(
            execute,
            plan,
            lambda first: plan_from(first, np.array(d_.qpos[arm_adr]), Q_HOME[None]),
            max_regrasps=cfg.max_regrasps,
        )
    finally:
        if renderer is not None:
            renderer.close()
    res, plan = att.result, att.plan
    timings["simulate"] = time.perf_counter() - t0
    metrics["regrasps"] = float(len(att.regrasps))
    warnings.extend(f"re-grasp: gave up {r}; backed out and took the next ranked grasp" for r in att.regrasps)
    if att.regrasps:
        metrics["grasp_rank"] = float(plan.grasp_index)
        metrics["grasps_tried"] = float(plan.tried)
        metrics["grasp_opening_m"] = plan.grasp_opening
        if hand_b is not None:
            metrics["grasp_hand_distance_m"] = float(np.linalg.norm(plan.grasp_T_base_ee[:3, 3] - hand_b))
    if centre is not None:  # the executed grasp's closing line, metres off the estimated mass centre
        metrics["grasp_centre_offset_m"] = closing_line_offset(ranked[plan.grasp_index], centre)
    metrics["sim_time_s"] = res.sim_time
    metrics["physics_cpu_s"] = att.physics_cpu_s
    metrics["render_wall_s"] = att.render_s
    metrics["real_time_factor"] = res.sim_time / max(att.physics_cpu_s, 1e-9)
    metrics["max_tracking_error_rad"] = att.max_tracking_error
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
