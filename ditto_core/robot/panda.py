"""The Franka Emika Panda: one URDF (``example-robot-data``, BSD-3/Apache-2.0) for both engines.

Pinocchio builds its kinematic model directly from the URDF; the MuJoCo model is generated from the
*same* URDF here (:func:`panda_mjcf`), joint origins, axes, limits and inertias copied verbatim, so the
forward kinematics agree to numerical precision (tested < 1e-6 m). MuJoCo cannot read the Collada
visual meshes, so the STL collision meshes serve as visuals too.

Frames: ``base`` is ``panda_link0``; the tool frame ``tcp`` is ``panda_hand_tcp`` (between the finger
pads, +z the approach direction, +y the finger closing axis). ``T_base_tcp`` maps tcp points to base.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditto_core.errors import SimulationError

__all__ = [
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "TCP_FRAME",
    "Q_HOME",
    "FINGER_OPEN",
    "PandaKinematics",
    "panda_urdf_path",
    "panda_mjcf",
    "actuator_gains",
    "rpy_to_matrix",
]

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
TCP_FRAME = "panda_hand_tcp"
# The SRDF's "default" state: elbow up, hand pointing down.
Q_HOME = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])
FINGER_OPEN = 0.04  # metres per finger, 8 cm stroke in total


def panda_urdf_path() -> Path:
    """Path of ``panda.urdf`` inside the installed ``example-robot-data`` wheel."""
    import importlib.metadata as md

    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError as exc:  # pragma: no cover - environment problem
        raise SimulationError(
            "the PyPI package example-robot-data is not installed (pip install example-robot-data)"
        ) from exc
    root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots/panda_description")))
    urdf = root / "urdf" / "panda.urdf"
    if not urdf.is_file():
        raise SimulationError(f"expected the Panda URDF at {urdf}, but it is missing")
    return urdf


def rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) -> (3, 3) rotation ``Rz @ Ry @ Rx``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, dtype=np.float64).reshape(9))
    return q


def _vec(text: str | None, n: int = 3) -> np.ndarray:
    if not text:
        return np.zeros(n)
    return np.array([float(x) for x in text.split()])


def _fmt(a: np.ndarray) -> str:
    return " ".join(f"{float(x):.10g}" for x in np.asarray(a).reshape(-1))


@dataclass(frozen=True)
class _Link:
    name: str
    inertial: tuple[np.ndarray, float, np.ndarray] | None  # pos, mass, fullinertia (6)
    meshes: tuple[str, ...]
    boxes: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]  # pos, R, size (full)


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    pos: np.ndarray
    R: np.ndarray
    axis: np.ndarray
    limits: tuple[float, float] | None


@functools.lru_cache(maxsize=1)
def _parse_urdf() -> tuple[dict[str, _Link], list[_Joint]]:
    urdf = panda_urdf_path()
    mesh_root = urdf.parent.parent
    root = ET.parse(urdf).getroot()
    links: dict[str, _Link] = {}
    for ln in root.findall("link"):
        inertial = None
        el = ln.find("inertial")
        if el is not None:
            mass_el = el.find("mass")
            mass = float(mass_el.get("value", "0")) if mass_el is not None else 0.0
            if mass > 0:
                o = el.find("origin")
                it = el.find("inertia")
                assert it is not None
                full = np.array([float(it.get(k, "0")) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")])
                inertial = (_vec(o.get("xyz") if o is not None else None), mass, full)
        meshes: list[str] = []
        boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for col in ln.findall("collision"):
            g = col.find("geometry")
            assert g is not None
            o = col.find("origin")
            pos = _vec(o.get("xyz") if o is not None else None)
            R = rpy_to_matrix(_vec(o.get("rpy") if o is not None else None))
            m = g.find("mesh")
            b = g.find("box")
            if m is not None:
                rel = m.get("filename", "").split("panda_description/", 1)[-1]
                meshes.append(str(mesh_root / rel))
            elif b is not None:
                boxes.append((pos, R, _vec(b.get("size"))))
        links[ln.get("name", "")] = _Link(ln.get("name", ""), inertial, tuple(meshes), tuple(boxes))
    joints: list[_Joint] = []
    for j in root.findall("joint"):
        o = j.find("origin")
        lim = j.find("limit")
        ax = j.find("axis")
        joints.append(
            _Joint(
                name=j.get("name", ""),
                kind=j.get("type", ""),
                parent=j.find("parent").get("link", ""),  # type: ignore[union-attr]
                child=j.find("child").get("link", ""),  # type: ignore[union-attr]
                pos=_vec(o.get("xyz") if o is not None else None),
                R=rpy_to_matrix(_vec(o.get("rpy") if o is not None else None)),
                axis=_vec(ax.get("xyz")) if ax is not None else np.array([1.0, 0, 0]),
                limits=(float(lim.get("lower", "0")), float(lim.get("upper", "0"))) if lim is not None else None,
            )
        )
    return links, joints


def panda_mjcf(
    *,
    prefix: str = "",
    base_pos: np.ndarray = np.zeros(3),
    base_quat_wxyz: np.ndarray = np.array([1.0, 0, 0, 0]),
    finger_friction: float = 1.5,
    arm_kp: float = 4000.0,
) -> tuple[str, str, str, str]:
    """MJCF snippets of the Panda generated from the URDF.

    Returns ``(assets, body, actuators, equality)`` XML strings to paste into ``<asset>``, ``<worldbody>``,
    ``<actuator>`` and ``<equality>``. Arm joints get position actuators named ``{prefix}act{i}`` with
    gain ``arm_kp`` (N m / rad), critical-ish damping ``kv`` and the Panda's torque limits (87 / 12 N m);
    a controller tracking ``q_d(t)`` sends ``q_d + (kv / kp) dq_d`` so the pair acts as PD with velocity
    feed-forward (see :func:`actuator_gains`); the two fingers are coupled by an equality
    and driven by one position actuator ``{prefix}gripper`` (ctrl = opening per finger, metres,
    force-limited to 70 N as the real hand; a negative ctrl saturates the force: a force-controlled grasp).
    Arm bodies use gravity compensation, as the Panda's controller does. Robot geoms are contype 2 /
    conaffinity 1: they touch the world, not each other.
    """
    links, joints = _parse_urdf()
    children: dict[str, list[_Joint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    assets: list[str] = []
    seen_mesh: set[str] = set()
    grey = 'rgba="0.92 0.92 0.94 1"'
    dark = 'rgba="0.25 0.25 0.27 1"'

    def geoms(link: _Link) -> str:
        out = []
        for mpath in link.meshes:
            mname = f"{prefix}{Path(mpath).stem}"
            if mname not in seen_mesh:
                seen_mesh.add(mname)
                assets.append(f'<mesh name="{mname}" file="{mpath}"/>')
            rgba = dark if "link7" in mpath or "link0" in mpath else grey
            out.append(
                f'<geom name="{prefix}{link.name}_col_{Path(mpath).stem}" type="mesh" mesh="{mname}" '
                f'contype="2" conaffinity="1" group="2" {rgba}/>'
            )
        for k, (pos, R, size) in enumerate(link.boxes):
            is_pad = k == len(link.boxes) - 1 and "finger" in link.name
            # MuJoCo's default contact softness scales with the effective mass, which is tiny for a
            # 15 g finger: an explicit stiffness keeps a 70 N grip from sinking into the object.
            fr = ' priority="1" solref="-40000 -400"' if "finger" in link.name else ""
            if is_pad:
                fr += f' friction="{finger_friction} 0.02 0.002" condim="4"'

            out.append(
                f'<geom name="{prefix}{link.name}_box{k}" type="box" pos="{_fmt(pos)}" quat="{_fmt(_quat_wxyz(R))}" '
                f'size="{_fmt(size / 2)}" contype="2" conaffinity="1" group="2" {dark} {fr}/>'
            )
        return "\n".join(out)

    def body(link_name: str, joint: _Joint | None) -> str:
        link = links[link_name]
        attrs = f'name="{prefix}{link_name}"'
        if joint is not None:
            attrs += f' pos="{_fmt(joint.pos)}" quat="{_fmt(_quat_wxyz(joint.R))}"'
        else:
            attrs += f' pos="{_fmt(base_pos)}" quat="{_fmt(base_quat_wxyz)}"'
        is_arm = link_name.startswith("panda_link") or link_name == "panda_hand"
        if is_arm or "finger" in link_name:
            attrs += ' gravcomp="1"'
        parts = [f"<body {attrs}>"]
        if link.inertial is not None:
            pos, mass, full = link.inertial
            parts.append(f'<inertial pos="{_fmt(pos)}" mass="{mass:.10g}" fullinertia="{_fmt(full)}"/>')
        if joint is not None and joint.kind in ("revolute", "prismatic"):
            jt = "hinge" if joint.kind == "revolute" else "slide"
            lo, hi = joint.limits or (0.0, 0.0)
            extra = ' damping="1" armature="0.1"' if jt == "hinge" else ' damping="5" armature="0.01"'
            parts.append(
                f'<joint name="{prefix}{joint.name}" type="{jt}" axis="{_fmt(joint.axis)}" range="{lo:.10g} {hi:.10g}"'
                f' limited="true"{extra}/>'
            )
        parts.append(geoms(link))
        if link_name == TCP_FRAME:
            parts.append(f'<site name="{prefix}tcp" size="0.005" rgba="1 0 0 0.5" group="4"/>')
        for cj in children.get(link_name, []):
            parts.append(body(cj.child, cj))
        parts.append("</body>")
        return "\n".join(parts)

    body_xml = body("panda_link0", None)
    acts = []
    kps, kvs = actuator_gains(arm_kp)
    for i, jn in enumerate(ARM_JOINTS):
        kp, kv = kps[i], kvs[i]
        lo, hi = next(j.limits for j in joints if j.name == jn) or (0.0, 0.0)
        acts.append(
            f'<position name="{prefix}act{i + 1}" joint="{prefix}{jn}" kp="{kp:g}" kv="{kv:.4g}" '
            f'ctrllimited="false" forcerange="-{87 if i < 4 else 12} {87 if i < 4 else 12}"/>'
        )
    acts.append(
        f'<position name="{prefix}gripper" joint="{prefix}{FINGER_JOINTS[0]}" kp="2000" kv="40" '
        f'ctrlrange="-{FINGER_OPEN} {FINGER_OPEN}" forcerange="-70 70"/>'
    )
    equality = (
        f'<joint joint1="{prefix}{FINGER_JOINTS[1]}" joint2="{prefix}{FINGER_JOINTS[0]}" polycoef="0 1 0 0 0" '
        'solref="0.005 1"/>'
    )
    return "\n".join(assets), body_xml, "\n".join(acts), equality


def actuator_gains(arm_kp: float = 4000.0) -> tuple[np.ndarray, np.ndarray]:
    """(7,) position gains kp (N m / rad) and (7,) velocity gains kv (N m s / rad) of the arm actuators."""
    kp = np.array([arm_kp] * 4 + [arm_kp / 4] * 3)
    kv = 2.0 * np.sqrt(kp) * np.array([1.0] * 4 + [0.6] * 3)
    return kp, kv


class PandaKinematics:
    """Pinocchio model of the 7 arm joints (fingers locked), built from the same URDF as the MuJoCo model.

    ``q``: (7,) float64 radians, order :data:`ARM_JOINTS`. ``fk(q)`` -> (4, 4) ``T_base_tcp``.
    """

    def __init__(self) -> None:
        import pinocchio as pin

        full = pin.buildModelFromUrdf(str(panda_urdf_path()))
        lock = [full.getJointId(n) for n in FINGER_JOINTS]
        self.model = pin.buildReducedModel(full, lock, pin.neutral(full))
        self.data = self.model.createData()
        self.tcp_id = self.model.getFrameId(TCP_FRAME)
        self.lower = np.array(self.model.lowerPositionLimit, dtype=np.float64)
        self.upper = np.array(self.model.upperPositionLimit, dtype=np.float64)
        self.velocity_limit = np.array(self.model.velocityLimit, dtype=np.float64)
        # Franka's datasheet: 15, 7.5, 10, 12.5, 15, 20, 20 rad/s^2.
        self.acceleration_limit = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
        self._pin = pin
        if self.model.nq != 7:
            raise SimulationError(f"expected 7 arm joints in the Panda model, found {self.model.nq}")

    def fk(self, q: np.ndarray, frame: str = TCP_FRAME) -> np.ndarray:
        """(4, 4) pose of ``frame`` in the base frame at joint angles ``q`` (7,)."""
        pin = self._pin
        fid = self.tcp_id if frame == TCP_FRAME else self.model.getFrameId(frame)
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        return np.array(self.data.oMf[fid].homogeneous)

    def fk_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``T_base_tcp`` (4, 4) and the (6, 7) Jacobian in the LOCAL_WORLD_ALIGNED frame (v, w)."""
        pin = self._pin
        q = np.asarray(q, dtype=np.float64)
        J = pin.computeFrameJacobian(self.model, self.data, q, self.tcp_id, pin.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacement(self.model, self.data, self.tcp_id)
        return np.array(self.data.oMf[self.tcp_id].homogeneous), np.array(J)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        q = np.asarray(q)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))
