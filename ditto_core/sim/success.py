"""Per-task success checks in the simulated scene (the issue's criteria, evaluated on the physics state).

* pick and place (coke_tray, sponge_tray, tennisball, cleanup_box): the object's centre rests inside
  the container's region (its footprint shrunk by 1 cm, below its rim plus the object's half height);
* hanoi_ring: the ring's centre lies on the peg's axis (within 1.5 cm) below the peg's top;
* plug_charger: the charger sits at the socket (position within the goal tolerance, yaw modulo pi);
* paperroll: the roll's axis is within the goal tolerance of vertical;
* pour_cup: at some moment the mug is tilted by >= the goal angle while its centre is over the bowl;
* drawer_open: the slide opened >= 10 cm; cabinet_open: the hinge opened >= 30 deg.

The checks read the simulator state: they judge the outcome, they are never inputs of the loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ditto_core.scenes.mjcf import joint_name
from ditto_core.scenes.spec import ObjectSpec, SceneSpec

__all__ = ["TaskMonitor", "TaskOutcome", "DRAWER_OPEN_M", "CABINET_OPEN_RAD", "PICK_PLACE_TASKS"]

DRAWER_OPEN_M = 0.10
CABINET_OPEN_RAD = float(np.deg2rad(30.0))
PICK_PLACE_TASKS = ("coke_tray", "sponge_tray", "tennisball", "cleanup_box")


@dataclass(frozen=True)
class TaskOutcome:
    ok: bool
    reason: str
    metrics: dict[str, float] = field(default_factory=dict)


def _body_pose(model: object, data: object, name: str) -> np.ndarray:
    import mujoco

    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    T = np.eye(4)
    T[:3, :3] = np.array(data.xmat[bid]).reshape(3, 3)  # type: ignore[attr-defined]
    T[:3, 3] = np.array(data.xpos[bid])  # type: ignore[attr-defined]
    return T


def _joint_value(model: object, data: object, obj: ObjectSpec) -> float:
    import mujoco

    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint_name(obj))
    return float(data.qpos[model.jnt_qposadr[jid]])  # type: ignore[attr-defined]


class TaskMonitor:
    """Watches one run: ``update`` every few simulation steps (for pour), ``outcome`` at the end."""

    def __init__(self, spec: SceneSpec) -> None:
        self.spec = spec
        self.obj = spec.manipulated
        self.sec = spec.secondary
        self.max_pour_tilt = 0.0
        self.max_tilt = 0.0

    def update(self, model: object, data: object) -> None:
        T = _body_pose(model, data, self.obj.name)
        axis = T[:3, :3] @ np.asarray(self.spec.goal.axis, dtype=np.float64)
        tilt = float(np.arccos(np.clip(axis[2] / np.linalg.norm(axis), -1, 1)))
        self.max_tilt = max(self.max_tilt, tilt)
        if self.spec.task == "pour_cup" and self.sec is not None:
            Ts = _body_pose(model, data, self.sec.name)
            if np.linalg.norm(T[:2, 3] - Ts[:2, 3]) < self.spec.goal.tol_pos:
                self.max_pour_tilt = max(self.max_pour_tilt, tilt)

    def outcome(self, model: object, data: object) -> TaskOutcome:
        task, goal = self.spec.task, self.spec.goal
        T = _body_pose(model, data, self.obj.name)
        if goal.kind == "slide_open" or task == "drawer_open":
            v = _joint_value(model, data, self.obj)
            return TaskOutcome(v >= DRAWER_OPEN_M, f"drawer opened {v * 100:.1f} cm (need >= 10 cm)", {"opening_m": v})
        if goal.kind == "hinge_open" or task == "cabinet_open":
            v = _joint_value(model, data, self.obj)
            deg = float(np.degrees(v))
            return TaskOutcome(
                v >= CABINET_OPEN_RAD, f"door opened {deg:.1f} deg (need >= 30 deg)", {"opening_deg": deg}
            )
        if goal.kind == "upright":
            axis = T[:3, :3] @ np.asarray(goal.axis, dtype=np.float64)
            ang = float(np.arccos(np.clip(abs(axis[2]) / np.linalg.norm(axis), -1, 1)))
            return TaskOutcome(
                ang <= goal.tol_rot,
                f"roll axis {np.degrees(ang):.1f} deg from vertical (need <= {np.degrees(goal.tol_rot):.0f})",
                {"tilt_deg": float(np.degrees(ang))},
            )
        if goal.kind == "pour":
            a = self.max_pour_tilt
            return TaskOutcome(
                a >= goal.angle,
                f"mug tilted {np.degrees(a):.0f} deg over the bowl (need >= {np.degrees(goal.angle):.0f})",
                {"pour_tilt_deg": float(np.degrees(a)), "max_tilt_deg": float(np.degrees(self.max_tilt))},
            )
        assert self.sec is not None, f"task {task} needs a secondary object"
        Ts = _body_pose(model, data, self.sec.name)
        p = (np.linalg.inv(Ts) @ T)[:3, 3]  # object centre in the secondary's frame
        if task == "hanoi_ring":
            peg = next(pt for pt in self.sec.parts if pt.shape == "cylinder")
            top = peg.pos[2] + peg.size[1]
            r = float(np.hypot(p[0] - peg.pos[0], p[1] - peg.pos[1]))
            ok = r < 0.015 and p[2] < top - 0.005
            return TaskOutcome(
                ok,
                f"ring {r * 1000:.0f} mm off the peg axis at height {p[2] * 100:.1f} cm (peg top {top * 100:.1f} cm)",
                {"peg_offset_m": r, "ring_height_m": float(p[2])},
            )
        if goal.kind == "insert" or task == "plug_charger":
            Tg = np.asarray(goal.T_secondary_object, dtype=np.float64)
            Tr = np.linalg.inv(Ts) @ T
            d = float(np.linalg.norm(Tr[:3, 3] - Tg[:3, 3]))
            R = Tg[:3, :3].T @ Tr[:3, :3]
            tilt = float(np.arccos(np.clip(R[2, 2], -1, 1)))
            yaw = float(np.arctan2(R[1, 0], R[0, 0]))
            yaw_err = min(abs(yaw), np.pi - abs(yaw))  # the two prongs are symmetric under a half turn
            ok = d <= goal.tol_pos and tilt <= goal.tol_rot and yaw_err <= goal.tol_rot
            return TaskOutcome(
                ok,
                f"plug {d * 1000:.0f} mm / {np.degrees(max(tilt, yaw_err)):.0f} deg from seated",
                {"plug_error_m": d, "plug_error_deg": float(np.degrees(max(tilt, yaw_err)))},
            )
        # container region
        lo, hi = self.sec.local_bounds()
        lo_o, hi_o = self.obj.local_bounds()
        half_h = float(hi_o[2] - lo_o[2]) / 2
        inside_xy = bool(np.all(p[:2] > lo[:2] + 0.01) and np.all(p[:2] < hi[:2] - 0.01))
        inside_z = bool(lo[2] - 0.01 < p[2] < hi[2] + half_h + 0.03)
        ok = inside_xy and inside_z
        return TaskOutcome(
            ok,
            f"object centre at ({p[0] * 100:.1f}, {p[1] * 100:.1f}, {p[2] * 100:.1f}) cm in the {self.sec.name} frame: "
            + ("inside" if ok else "outside")
            + " its region",
            {"in_container_xy": float(inside_xy), "height_in_container_m": float(p[2])},
        )
