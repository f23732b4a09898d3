"""Position-controlled execution of a :class:`~ditto_core.robot.plan.MotionPlan` in MuJoCo.

As in the paper (Sec. III-C, "we stop in between to close the gripper and confirm the grasp") the run
has separate phases: approach (free motion to the pre-grasp, straight move in), close and check the
grasp (fingers stopped by the object and touching it), follow the warped trajectory, release,
retreat. The arm tracks the timed joint splines with its position actuators; the hand is a
force-limited position actuator.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ditto_core.robot.panda import ARM_JOINTS, FINGER_JOINTS, FINGER_OPEN
from ditto_core.robot.plan import MotionPlan
from ditto_core.robot.timing import TimedPath

__all__ = ["ExecConfig", "ExecutionResult", "execute_plan", "closed_as_planned"]


@dataclass(frozen=True)
class ExecConfig:
    close_time: float = 0.8  # seconds to close the hand
    open_time: float = 0.5  # seconds to open it
    settle_time: float = 0.8  # seconds after the retreat before the success check
    min_finger_gap: float = 0.003  # metres per finger: a hand closed further caught nothing
    video_fps: float = 12.5
    max_tracking_error: float = 0.25  # radians: larger means the arm is blocked (collision)
    # compliant following: while the hand holds the object, the arm's joint stiffness is this fraction of
    # the free-motion stiffness, so where the planned path and the object's real motion differ (a drawer
    # slide or a door hinge constrains it; the warp is never exact) the hand pushes with a bounded force
    # (~3 kN/m at the hand instead of ~11 kN/m) that the finger friction holds, instead of tearing the
    # hand off the handle; gravity compensation keeps the compliant arm from sagging
    follow_stiffness: float = 0.25
    # the closed hand squeezes with this actuator force (N; the real Panda hand's continuous grasp force is 70 N):
    # the finger target is set so far inside the object that the force-limited actuator saturates, as the real
    # hand's force-controlled grasp (before, the target was 0 m and the force fell with the width: 20 N on 2 cm)
    grip_force: float = 70.0
    # the arm is compliant (this fraction of its stiffness) while the hand closes: the Panda's fingers are coupled,
    # so on a fixed part (a door handle) a grasp centred a few mm off lets one finger meet the part first and,
    # with a stiff arm, stop both (before: "closed to 19 mm without both fingers touching"); a compliant arm lets
    # the finger force centre the hand on the part, as an impedance-controlled arm does
    close_stiffness: float = 0.25
    # slip detection while following (what a real hand senses: its width and its contacts): the object is lost
    # when the fingers close this much further per finger than at the grasp, or stay off it this long
    slip_closure: float = 0.003
    slip_time: float = 0.15
    # the hand closed to less than this fraction of the planned width (the object's width between the contact
    # patches, measured on the cloud) pinched an edge or a corner, not the faces it was planned on: the fingers slid
    # past them as the object turned (plug_charger: 17-34 mm on 50-66 mm planned, ratios 0.35-0.51; grips held as
    # planned close to 0.62 (a squeezed sponge) .. 1.0); the hand re-opens and backs out (a re-grasp)
    min_closed_ratio: float = 0.55


@dataclass
class ExecutionResult:
    """What happened: per phase ok/reason, a few metrics and the video frames (viewer camera)."""

    grasp_ok: bool = False
    grasp_reason: str = ""
    motion_ok: bool = False
    motion_reason: str = ""
    finger_gap: float = float("nan")
    max_tracking_error: float = 0.0
    sim_time: float = 0.0
    wall_time_physics: float = 0.0  # CPU seconds spent in mj_step
    wall_time_render: float = 0.0
    frames: list[np.ndarray] = field(default_factory=list)
    grasp_contacts: list[str] = field(default_factory=list)
    # the grasp failed at the close (missed, pinched an edge or corner) and the hand re-opened and backed out to the
    # pre-grasp: the next ranked grasp can be tried from here
    backed_out: bool = False


class _Sim:
    def __init__(self, model: object, data: object, frame_cb: Callable[[], None] | None, fps: float) -> None:
        import mujoco

        self.m, self.d, self.mj = model, data, mujoco
        self.arm_q = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ARM_JOINTS]  # type: ignore[attr-defined]
        self.arm_act = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"act{i + 1}") for i in range(7)]
        self.grip_act = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper")
        self.finger_q = [
            model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]  # type: ignore[attr-defined]
            for j in FINGER_JOINTS
        ]
        self.dt = float(model.opt.timestep)  # type: ignore[attr-defined]
        self.grip_kp = float(model.actuator_gainprm[self.grip_act][0])  # type: ignore[attr-defined]
        gain = np.array([model.actuator_gainprm[a][0] for a in self.arm_act])  # type: ignore[attr-defined]
        kv = np.array([-model.actuator_biasprm[a][2] for a in self.arm_act])  # type: ignore[attr-defined]
        self.kp0, self.kv0 = gain, kv
        self.ff = kv / gain  # velocity feed-forward: kp (q_d + ff dq_d - q) - kv dq = PD on the error
        self.frame_cb, self.frame_dt = frame_cb, 1.0 / fps
        self.next_frame = 0.0
        self.t_phys = 0.0
        self.t_render = 0.0
        self.max_err = 0.0
        self.q_target = self.q()

    def set_stiffness(self, scale: float) -> None:
        """Scale the arm's position gains by ``scale`` (damping by its square root: the same damping ratio)."""
        kp = self.kp0 * scale
        kv = self.kv0 * np.sqrt(scale)
        for i, a in enumerate(self.arm_act):
            self.m.actuator_gainprm[a][0] = kp[i]  # type: ignore[attr-defined]
            self.m.actuator_biasprm[a][1] = -kp[i]  # type: ignore[attr-defined]
            self.m.actuator_biasprm[a][2] = -kv[i]  # type: ignore[attr-defined]
        self.ff = kv / kp

    def q(self) -> np.ndarray:
        return np.array(self.d.qpos[self.arm_q])  # type: ignore[attr-defined]

    def finger(self) -> float:
        return float(np.mean(self.d.qpos[self.finger_q]))  # type: ignore[attr-defined]

    def step(self, q_cmd: np.ndarray | None, grip: float | None, qd_cmd: np.ndarray | None = None) -> None:
        if q_cmd is not None:
            ff = 0.0 if qd_cmd is None else self.ff * qd_cmd
            self.d.ctrl[self.arm_act] = q_cmd + ff  # type: ignore[attr-defined]
        if grip is not None:
            self.d.ctrl[self.grip_act] = grip  # type: ignore[attr-defined]
        t0 = time.process_time()  # CPU time: fair on a shared machine
        self.mj.mj_step(self.m, self.d)
        self.t_phys += time.process_time() - t0
        if q_cmd is not None:
            self.q_target = np.array(q_cmd)
            self.max_err = max(self.max_err, float(np.abs(self.q() - q_cmd).max()))
        if self.frame_cb is not None and self.d.time >= self.next_frame:  # type: ignore[attr-defined]
            t1 = time.perf_counter()
            self.frame_cb()
            self.t_render += time.perf_counter() - t1
            self.next_frame += self.frame_dt

    def follow(
        self,
        path: TimedPath,
        grip: float | None,
        *,
        stop_error: float = np.inf,
        watch: Callable[[], None] | None = None,
        watch_dt: float = 0.01,
    ) -> bool:
        """Track ``path``; False (and stop) when the tracking error exceeds ``stop_error``. ``watch`` is called
        every ``watch_dt`` simulated seconds (slip monitoring)."""
        n = int(np.ceil(path.duration / self.dt))
        every = max(1, int(round(watch_dt / self.dt)))
        for k in range(1, n + 1):
            t = k * self.dt
            self.step(path.sample(t), grip, path.velocity(t))
            if watch is not None and k % every == 0:
                watch()
            if self.max_err > stop_error:
                return False
        return True

    def hold(self, seconds: float, grip: float | None) -> None:
        q = self.q_target
        for _ in range(int(np.ceil(seconds / self.dt))):
            self.step(q, grip)


class _Backward:
    """``path`` run backwards from ``t_from`` to ``t_to`` seconds (the straight move in, undone)."""

    def __init__(self, path: TimedPath, t_from: float, t_to: float) -> None:
        self.path, self.t_from = path, t_from
        self.duration = max(t_from - t_to, 0.0)

    def sample(self, t: float) -> np.ndarray:
        return self.path.sample(self.t_from - t)

    def velocity(self, t: float) -> np.ndarray:
        return -self.path.velocity(self.t_from - t)


def closed_as_planned(gap: float, width: float, cfg: ExecConfig) -> bool:
    """Whether a hand closed to ``gap`` metres per finger holds an object planned ``width`` metres wide as planned
    (``2 gap >= min_closed_ratio * width``; an unknown width (nan) passes)."""
    return not np.isfinite(width) or 2 * gap >= cfg.min_closed_ratio * width


class _SlipWatch:
    """Called during the follow: notes when the hand lost the object, from what a real hand senses: the fingers
    closing further than at the grasp (``slip_closure`` per finger) or no contact on both fingers for
    ``slip_time`` seconds. ``lost_at``: simulated seconds into the follow, ``why``: which sign."""

    def __init__(self, sim: _Sim, model: object, data: object, bodies: set[int], gap: float, cfg: ExecConfig) -> None:
        self.sim, self.model, self.data, self.bodies, self.gap0, self.cfg = sim, model, data, bodies, gap, cfg
        self.t0 = float(data.time)  # type: ignore[attr-defined]
        self.off_since: float | None = None
        self.lost_at: float | None = None
        self.why = ""

    def __call__(self) -> None:
        if self.lost_at is not None:
            return
        t = float(self.data.time)  # type: ignore[attr-defined]
        if self.sim.finger() < self.gap0 - self.cfg.slip_closure:
            self.why = f"fingers closed {2 * (self.gap0 - self.sim.finger()) * 1000:.0f} mm further"
            self._lost(t)
            return
        if _hand_touches(self.model, self.data, self.bodies):
            self.off_since = None
            return
        self.off_since = t if self.off_since is None else self.off_since
        if t - self.off_since >= self.cfg.slip_time:
            self.why = "contact lost"
            self._lost(self.off_since)

    def _lost(self, t: float) -> None:
        self.lost_at = t - self.t0


def _hand_touches(model: object, data: object, body_ids: set[int]) -> bool:
    import mujoco

    fingers = {
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_leftfinger"),
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_rightfinger"),
    }
    touched = set()
    for i in range(data.ncon):  # type: ignore[attr-defined]
        c = data.contact[i]  # type: ignore[attr-defined]
        b1 = int(model.geom_bodyid[c.geom1])  # type: ignore[attr-defined]
        b2 = int(model.geom_bodyid[c.geom2])  # type: ignore[attr-defined]
        if b1 in fingers and b2 in body_ids:
            touched.add(b1)
        elif b2 in fingers and b1 in body_ids:
            touched.add(b2)
    return len(touched) == 2


def _robot_contacts(model: object, data: object) -> list[str]:
    """``robot geom:other geom`` for every contact of the arm or hand with something else."""
    import mujoco

    names = set()
    for i in range(data.ncon):  # type: ignore[attr-defined]
        c = data.contact[i]  # type: ignore[attr-defined]
        n1 = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom1) or str(c.geom1)
        n2 = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom2) or str(c.geom2)
        r1, r2 = n1.startswith("panda_"), n2.startswith("panda_")
        if r1 != r2:
            names.add(f"{n1}:{n2}" if r1 else f"{n2}:{n1}")
    return sorted(names)


def _finger_contacts(model: object, data: object) -> list[str]:
    """Names of the geoms the fingers touch (for the RUN document's diagnostics)."""
    import mujoco

    names = set()
    for i in range(data.ncon):  # type: ignore[attr-defined]
        c = data.contact[i]  # type: ignore[attr-defined]
        n1 = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom1) or ""
        n2 = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, c.geom2) or ""
        if "finger" in n1 and "finger" not in n2:
            names.add(f"{n1}:{n2}")
        elif "finger" in n2 and "finger" not in n1:
            names.add(f"{n2}:{n1}")
    return sorted(names)


def execute_plan(
    model: object,
    data: object,
    plan: MotionPlan,
    *,
    object_bodies: set[int],
    config: ExecConfig | None = None,
    frame_cb: Callable[[], None] | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> ExecutionResult:
    """Run the plan; ``object_bodies`` are the MuJoCo body ids the hand should hold (the manipulated body).

    ``frame_cb`` is called at ``config.video_fps`` of simulated time (it renders a video frame).
    The execution stops early when the grasp check fails (the run's ``grasp`` phase) or the arm is
    blocked (tracking error above ``max_tracking_error``: the ``motion`` phase).
    """
    cfg = config or ExecConfig()
    sim = _Sim(model, data, frame_cb, cfg.video_fps)
    # the hand opens only as far as the grasp was planned with (pre-shaped next to another part of the object)
    open_q = float(min(FINGER_OPEN, plan.grasp_opening / 2))
    res = ExecutionResult()
    t_wall = time.perf_counter()

    def report(f: float, s: str) -> None:
        if progress is not None:
            progress(f, s)

    report(0.0, "approach")
    if not sim.follow(plan.approach, open_q, stop_error=cfg.max_tracking_error):
        hit = ", ".join(_robot_contacts(model, data)) or "no contact found"
        res.motion_reason = f"blocked during the approach (tracking error {sim.max_err:.2f} rad): {hit}"
        res.grasp_reason = "not attempted"
        return _finish(res, sim, t_wall)
    report(0.3, "close")
    squeeze = -cfg.grip_force / sim.grip_kp  # a finger target this far inside saturates the 70 N actuator
    sim.set_stiffness(cfg.close_stiffness)
    sim.hold(cfg.close_time, squeeze)
    gap = sim.finger()
    res.finger_gap = gap
    touching = _hand_touches(model, data, object_bodies)
    res.grasp_contacts = _finger_contacts(model, data)
    pinched = not closed_as_planned(gap, plan.grasp_width, cfg)
    if gap < cfg.min_finger_gap or not touching or pinched:
        # a squeeze on nothing pushes the light fingers past their soft closed limit (gap < 0): report 0 mm
        res.grasp_reason = f"the hand closed to {2 * max(gap, 0.0) * 1000:.1f} mm" + (
            "" if touching else " without both fingers touching the object"
        )
        if touching and pinched and gap >= cfg.min_finger_gap:
            res.grasp_reason += f" of the planned {plan.grasp_width * 1000:.0f} mm (an edge or corner pinch)"
        res.motion_reason = "not attempted"
        sim.hold(cfg.open_time, open_q)
        sim.set_stiffness(1.0)
        if plan.approach_in_s > 0:  # back out along the straight move in, to the pre-grasp
            back = _Backward(plan.approach, plan.approach.duration, plan.approach.duration - plan.approach_in_s)
            res.backed_out = sim.follow(back, open_q, stop_error=cfg.max_tracking_error)  # type: ignore[arg-type]
        return _finish(res, sim, t_wall)
    res.grasp_ok = True
    report(0.45, "follow")
    sim.max_err = 0.0
    sim.set_stiffness(cfg.follow_stiffness)
    slip = _SlipWatch(sim, model, data, object_bodies, gap, cfg)
    tracked = sim.follow(plan.follow, squeeze, stop_error=cfg.max_tracking_error, watch=slip)
    hit = ", ".join(_robot_contacts(model, data))
    held = _hand_touches(model, data, object_bodies) and slip.lost_at is None
    follow_err = sim.max_err
    report(0.8, "release")
    sim.hold(cfg.open_time, open_q)
    sim.set_stiffness(1.0)
    report(0.85, "retreat")
    if tracked:
        sim.follow(plan.retreat, open_q)
    sim.hold(cfg.settle_time, open_q)
    if not tracked:
        res.motion_reason = (
            f"the arm could not track the trajectory (error {follow_err:.2f} rad), blocked: {hit or 'no contact'}"
        )
    elif not held:
        # closing further: the object turned or slid between the pads (it may still arrive); no contact: it fell out
        where = "in" if slip.why.startswith("fingers closed") else "out of"
        res.motion_reason = f"the object slipped {where} the hand during the trajectory" + (
            "" if slip.lost_at is None else f" ({slip.why}, {slip.lost_at:.1f} s into it)"
        )
    else:
        res.motion_ok = True
    report(1.0, "done")
    return _finish(res, sim, t_wall)


def _finish(res: ExecutionResult, sim: _Sim, t_wall: float) -> ExecutionResult:
    res.max_tracking_error = sim.max_err
    res.sim_time = float(sim.d.time)  # type: ignore[attr-defined]
    res.wall_time_physics = sim.t_phys
    res.wall_time_render = sim.t_render
    return res
