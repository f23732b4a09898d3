"""What the viewer reads from a run: grasp poses, the joint trajectory and the robot base, the
Panda's meshes placed by Pinocchio forward kinematics (the ``example-robot-data`` URDF), and the
robot layer of a warp's scene that draws them (:class:`RobotLayer`).

The RUN document is written by the robot helper; these readers accept the field names it may use
and return ``None`` when a run stores nothing of the kind, so the viewer shows what exists.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from server.viewer.scene import COLORS, SceneNodes, gripper_lines, wxyz_pos

__all__ = [
    "PandaModel",
    "RobotLayer",
    "poses",
    "first",
    "grasp_poses",
    "joint_plan",
    "plan_times",
    "simulated_base_in_camera",
    "stored_base",
]


def poses(value: Any) -> np.ndarray | None:
    """A 4x4 nested list or a list of them -> (N, 4, 4) float64; None when absent or malformed."""
    if value is None:
        return None
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if a.ndim == 2 and a.shape == (4, 4):
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (4, 4) or len(a) == 0 or not np.all(np.isfinite(a)):
        return None
    return a


def first(doc: Any, keys: Sequence[str]) -> Any:
    """The value of the first of ``keys`` present (not None) in the dict ``doc``."""
    if not isinstance(doc, dict):
        return None
    for k in keys:
        if doc.get(k) is not None:
            return doc[k]
    return None


def simulated_base_in_camera(task: str, seed: int, resolution: tuple[int, int]) -> np.ndarray | None:
    """``T_cam_base`` (4, 4) of the simulated live scene ``(task, seed)``: the arm base in the observation
    camera frame, from the scene description alone (no rendering). None when the simulator is missing."""
    try:
        from ditto_core.scenes import sample_scene
        from ditto_core.sim.demo import live_scene_seed  # live scene n is sample_scene(task, live_scene_seed(n))
        from ditto_core.sim.live import Q_OBSERVE
        from ditto_core.sim.scene import build_sim_scene

        spec = sample_scene(task, live_scene_seed(seed))
        sim = build_sim_scene(spec, camera="static", resolution=resolution, q_start=Q_OBSERVE)
        T_base_cam = np.linalg.inv(sim.T_world_base) @ sim.camera.T_world_cam()
    except Exception:  # the sim package or the task is not available: no robot in the viewer
        return None
    return np.asarray(np.linalg.inv(T_base_cam), dtype=np.float64)


def observation_pose() -> np.ndarray | None:
    """The arm's joint positions while the live image is taken (7,), or None without the sim package."""
    try:
        from ditto_core.sim.live import Q_OBSERVE
    except Exception:
        return None
    return np.asarray(Q_OBSERVE, dtype=np.float64)


def _candidate_poses(value: Any) -> np.ndarray | None:
    """The RUN document's ``grasp_candidates`` (dicts with ``T_cam_ee``) or a list of 4x4 lists -> (N, 4, 4)."""
    if isinstance(value, list) and value and all(isinstance(c, dict) for c in value):
        value = [first(c, ("T_cam_ee", "T_cam_grasp", "pose")) for c in value]
        if any(v is None for v in value):
            return None
    return poses(value)


def stored_base(run_doc: dict[str, Any]) -> np.ndarray | None:
    """``T_cam_base`` (4, 4) stored in the RUN document (or the inverse of a stored ``T_base_cam``)."""
    stored = poses(first(run_doc, ("T_cam_base", "T_camera_base")))
    if stored is None:
        T_base_cam = poses(first(run_doc, ("T_base_cam",)))
        stored = np.linalg.inv(T_base_cam) if T_base_cam is not None else None
    return None if stored is None else stored[0]


def plan_times(run_doc: dict[str, Any]) -> np.ndarray | None:
    """Seconds of the stored joint trajectory's samples (K,), or None when it stores no times."""
    plan = first(run_doc, ("joint_trajectory",))
    if not isinstance(plan, list) or not plan or not all(isinstance(w, dict) and "t" in w for w in plan):
        return None
    try:
        return np.asarray([float(w["t"]) for w in plan], dtype=np.float64)
    except (TypeError, ValueError):
        return None


def grasp_poses(
    run_doc: dict[str, Any], T_cam_base: np.ndarray | None = None
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(candidates (N, 4, 4) or None, chosen (4, 4) or None), camera frame of the live scene.

    The RUN document's ``grasp.T_base_ee`` (robot base frame) is mapped with ``T_cam_base`` when given.
    """
    grasp = run_doc.get("grasp")
    T_cam_base = stored_base(run_doc) if stored_base(run_doc) is not None else T_cam_base
    cands = _candidate_poses(first(run_doc, ("grasp_candidates", "candidates")))
    if cands is None:
        cands = _candidate_poses(first(grasp, ("candidates", "grasp_candidates", "T_cam_candidates")))
    chosen = poses(first(run_doc, ("chosen_grasp", "T_cam_grasp")))
    if chosen is None:
        chosen = poses(first(grasp, ("T_cam_ee", "T_cam_grasp", "chosen", "pose")))
    if chosen is None and T_cam_base is not None:
        T_base_ee = poses(first(grasp, ("T_base_ee",)))
        chosen = T_cam_base @ T_base_ee if T_base_ee is not None else None
    return cands, (chosen[0] if chosen is not None else None)


def joint_plan(run_doc: dict[str, Any], T_cam_base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(q (K, >=7) joint positions along the plan, T_cam_base (4, 4)) or None when not stored.

    Without a stored plan but with a known base (``T_cam_base``), the arm's observation pose (K = 1).
    """
    plan = first(run_doc, ("joint_trajectory", "q_trajectory", "plan", "joint_positions", "qs"))
    if isinstance(plan, dict):
        plan = first(plan, ("q", "positions", "joints"))
    if isinstance(plan, list) and not plan:
        plan = None
    if isinstance(plan, list) and all(isinstance(w, dict) for w in plan):
        # RUN document waypoints {t, q (7), gripper (opening, m)} -> 7 arm + 2 finger joint positions
        try:
            plan = [list(w["q"]) + [float(w.get("gripper", 0.08)) / 2] * 2 for w in plan]
        except (KeyError, TypeError, ValueError):
            return None
    stored = stored_base(run_doc)
    if stored is None and T_cam_base is not None:
        stored = np.asarray(T_cam_base, dtype=np.float64)
    T_cam_base = None if stored is None else stored[None]
    if plan is None and T_cam_base is not None:
        plan = observation_pose()
        plan = None if plan is None else plan[None]
    if plan is None or T_cam_base is None:
        return None
    try:
        q = np.asarray(plan, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if q.ndim != 2 or q.shape[1] < 7 or len(q) == 0 or not np.all(np.isfinite(q)):
        return None
    return q, T_cam_base[0]


class PandaModel:
    """The Panda's collision meshes (STL; the Collada visuals need pycollada) and the fingers' collision
    boxes, placed by Pinocchio FK.

    Placements are in the robot base frame ``panda_link0``.
    """

    def __init__(self) -> None:
        import pinocchio as pin
        import trimesh

        from ditto_core.robot.panda import panda_urdf_path

        urdf = panda_urdf_path()
        # package://example-robot-data/robots/panda_description/... resolves against .../share
        pkg = urdf.parents[4]
        self._pin = pin
        models = pin.buildModelsFromUrdf(str(urdf), [str(pkg)], geometry_types=pin.GeometryType.COLLISION)
        self.model, self.geom = models[0], models[1]
        self.data = self.model.createData()
        self.gdata = pin.GeometryData(self.geom)
        self.meshes: list[tuple[str, Any]] = []
        for g in self.geom.geometryObjects:
            path = str(g.meshPath)
            mesh: Any = None
            if path.lower().endswith((".stl", ".obj")):
                mesh = trimesh.load(path, force="mesh")
                mesh.visual.face_colors = (235, 235, 240, 255)
            elif hasattr(g.geometry, "halfSide"):  # the fingers' collision boxes
                mesh = trimesh.creation.box(extents=2.0 * np.asarray(g.geometry.halfSide, dtype=np.float64))
                mesh.visual.face_colors = (90, 90, 100, 255)
            self.meshes.append((g.name, mesh))

    def placements(self, q: np.ndarray) -> list[tuple[str, Any, np.ndarray]]:
        """(name, trimesh mesh, T_base_mesh (4, 4)) for every mesh at joint positions ``q`` (7 or 9)."""
        pin = self._pin
        full = pin.neutral(self.model)
        n = min(len(q), self.model.nq)
        full[:n] = q[:n]
        if len(q) == 7 and self.model.nq >= 9:
            full[7:9] = 0.04  # fingers open
        pin.forwardKinematics(self.model, self.data, full)
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata)
        return [
            (name, mesh, np.asarray(M.homogeneous))
            for (name, mesh), M in zip(self.meshes, self.gdata.oMg, strict=False)
            if mesh is not None
        ]


class RobotLayer:
    """The robot part of a warp's scene (live camera frame): the run's grasp candidates and chosen grasp,
    and the Panda placed along the run's joint trajectory.

    It draws into the viewer's :class:`~server.viewer.scene.SceneNodes` under ``/grasps`` and ``/robot``
    and returns the texts the viewer's GUI shows; the viewer owns the sliders.
    """

    def __init__(self, nodes: SceneNodes) -> None:
        self.nodes = nodes
        self.plan: np.ndarray | None = None  # (N, 7+) joint positions, radians
        self.plan_t: np.ndarray | None = None  # (N,) seconds of the plan's samples, when the run stores them
        self.T_cam_base = np.eye(4)
        self._robot: PandaModel | None = None
        self._sim_bases: dict[tuple[str, int, tuple[int, int]], np.ndarray | None] = {}

    @property
    def num_samples(self) -> int:
        """Waypoints of the loaded plan (0 when none is loaded)."""
        return 0 if self.plan is None else len(self.plan)

    def simulated_base(self, key: tuple[str, int, tuple[int, int]] | None) -> np.ndarray | None:
        """``T_cam_base`` of a simulated live scene (task, seed, resolution), cached; None for uploaded scenes."""
        if key is None:
            return None
        if key not in self._sim_bases:
            self._sim_bases[key] = simulated_base_in_camera(*key)
        return self._sim_bases[key]

    def show_grasps(self, run_doc: dict[str, Any], T_cam_base: np.ndarray | None) -> None:
        """Grasp candidates (small axes + grey gripper outlines) and the chosen grasp (green) of ``run_doc``."""
        scene = self.nodes.scene
        cands, chosen = grasp_poses(run_doc, T_cam_base)
        if cands is not None:
            wxyz = np.stack([wxyz_pos(t)[0] for t in cands])
            pos = cands[:, :3, 3]
            self.nodes.add(
                "/grasps/candidates",
                lambda: scene.add_batched_axes("/grasps/candidates", wxyz, pos, axes_length=0.02, axes_radius=0.001),
            )
            self.nodes.add(
                "/grasps/candidate_lines",
                lambda: scene.add_line_segments(
                    "/grasps/candidate_lines", gripper_lines(cands), COLORS["grasp"], thickness=0.0015
                ),
            )
        if chosen is not None:
            q, p = wxyz_pos(chosen)
            self.nodes.add(
                "/grasps/chosen",
                lambda: scene.add_frame("/grasps/chosen", axes_length=0.08, axes_radius=0.004, wxyz=q, position=p),
            )
            self.nodes.add(
                "/grasps/chosen_lines",
                lambda: scene.add_line_segments(
                    "/grasps/chosen_lines", gripper_lines(chosen[None]), COLORS["chosen_grasp"], thickness=0.004
                ),
            )

    def load(self, run_doc: dict[str, Any], T_cam_base: np.ndarray | None) -> str:
        """Load the run's joint trajectory (``plan`` stays None when it stores none) and return the text
        describing it; the Panda is not drawn until :meth:`show_at`."""
        plan = joint_plan(run_doc, T_cam_base)
        self.plan = None
        if plan is None:
            return "This warp has no run with a stored joint trajectory."
        try:
            if self._robot is None:
                self._robot = PandaModel()
        except Exception as exc:  # the URDF or its meshes are not available
            return f"Panda model unavailable: {exc}"
        self.plan, self.T_cam_base = plan
        times = plan_times(run_doc)
        self.plan_t = times if times is not None and len(times) == len(self.plan) else None
        if len(self.plan) <= 1:
            return "Panda in its observation pose (the run stores no joint trajectory)."
        return f"Panda along the plan: {len(self.plan)} waypoints" + (
            f" over {self.plan_t[-1]:.1f} s of simulated time." if self.plan_t is not None else "."
        )

    def show_at(self, k: int) -> str | None:
        """Place the Panda's meshes at waypoint ``k`` (clipped); the new text when the plan is timed, else None."""
        if self.plan is None or self._robot is None:
            return None
        k = int(np.clip(k, 0, len(self.plan) - 1))
        for i, (name, mesh, T) in enumerate(self._robot.placements(self.plan[k])):
            node = f"/robot/{i}_{name}"
            q, p = wxyz_pos(self.T_cam_base @ T)
            h = self.nodes.nodes.get(node)
            if h is None:
                self.nodes.nodes[node] = self.nodes.scene.add_mesh_trimesh(node, mesh, wxyz=q, position=p)
            else:
                h.wxyz, h.position = q, p
        if self.plan_t is None:
            return None
        return (
            f"Panda along the executed plan: sample {k + 1}/{len(self.plan)}, "
            f"t = {self.plan_t[k]:.2f} s of {self.plan_t[-1]:.2f} s."
        )
