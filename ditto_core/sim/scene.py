"""Physical execution scenes: a task scene of :mod:`ditto_core.scenes` plus the Panda on its mobile base.

The task geometry (objects, containers, drawer and cabinet articulations, textures) comes from
``ditto_core.scenes`` so the live observation looks like the benchmark demonstrations; this module
adds what execution needs: the arm (generated from the same URDF as the IK model,
:func:`ditto_core.robot.panda.panda_mjcf`), the mobile base it stands on, its actuators, contact
settings for stable grasps (elliptic friction cones, high impedance ratio), a viewer camera for the
video, and the observation camera (``static``: the scene's camera, as the paper records demos and
live views with the same ZED; ``robot``: a mast camera fixed on the mobile base).

World frame: the scene's (table top at z = 0, +z up). ``T_world_base`` places ``panda_link0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ditto_core.errors import InvalidConfig, SimulationError
from ditto_core.robot.panda import ARM_JOINTS, FINGER_JOINTS, FINGER_OPEN, Q_HOME, panda_mjcf
from ditto_core.scenes.mjcf import apply_scene_state, scene_to_mjcf
from ditto_core.scenes.spec import CameraSpec, SceneSpec

__all__ = [
    "CameraMode",
    "RobotPlacement",
    "PhysicsConfig",
    "SimScene",
    "build_sim_scene",
    "robot_camera",
    "VIEWER_CAMERA",
]

CameraMode = Literal["static", "robot"]
VIEWER_CAMERA = "viewer"


@dataclass(frozen=True)
class RobotPlacement:
    """Where the mobile base parks: ``panda_link0`` at ``pos`` (world, metres), rotated ``yaw`` (rad) about +z.

    The default parks the base in front of the table's middle, facing +y (away from the camera),
    10 cm below the table top, like the paper's Panda on a mobile base in front of the furniture;
    the observation camera (a head camera on the base) looks over it.
    """

    pos: tuple[float, float, float] = (0.0, -0.56, -0.1)
    yaw: float = float(np.pi / 2)

    def T_world_base(self) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        T = np.eye(4)
        T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        T[:3, 3] = self.pos
        return T


@dataclass(frozen=True)
class PhysicsConfig:
    timestep: float = 0.002  # seconds
    impratio: float = 10.0  # elliptic cones with high impedance ratio: fingers do not let objects slip
    noslip_iterations: int = 3
    finger_friction: float = 1.5
    arm_kp: float = 4000.0  # N m / rad of the position actuators of joints 1-4 (5-7: a quarter)


@dataclass(frozen=True)
class SimScene:
    """A compiled-ready execution scene.

    Attributes:
        spec: the task scene.
        mjcf: the MJCF text (table, objects, robot, cameras).
        T_world_base: (4, 4) arm base in the world.
        camera: the observation camera (world pose via ``camera.T_world_cam()``, OpenCV axes).
        q_start: (7,) arm configuration at the live observation.
    """

    spec: SceneSpec
    mjcf: str
    T_world_base: np.ndarray
    camera: CameraSpec
    q_start: np.ndarray

    def compile(self) -> tuple[object, object]:
        """``(mujoco.MjModel, mujoco.MjData)`` at the scene's initial state (arm at ``q_start``, open hand)."""
        import mujoco

        try:
            model = mujoco.MjModel.from_xml_string(self.mjcf)
        except ValueError as exc:
            raise SimulationError(f"the physical scene of task {self.spec.task!r} does not compile: {exc}") from exc
        data = mujoco.MjData(model)
        apply_scene_state(model, data, self.spec)
        set_arm(model, data, self.q_start, FINGER_OPEN)
        mujoco.mj_forward(model, data)
        return model, data


def set_arm(model: object, data: object, q: np.ndarray, finger: float) -> None:
    """Write arm joints ``q`` (7,) and finger opening (m per finger) into qpos and the actuator targets."""
    import mujoco

    m, d = model, data
    for i, jn in enumerate(ARM_JOINTS):
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
        d.qpos[m.jnt_qposadr[jid]] = q[i]  # type: ignore[attr-defined]
        aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"act{i + 1}")
        d.ctrl[aid] = q[i]  # type: ignore[attr-defined]
    for jn in FINGER_JOINTS:
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
        d.qpos[m.jnt_qposadr[jid]] = finger  # type: ignore[attr-defined]
    d.ctrl[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, "gripper")] = finger  # type: ignore[attr-defined]


def robot_camera(placement: RobotPlacement, *, height: float = 0.62, lookat=(0.05, 0.05, 0.0)) -> CameraSpec:
    """A camera on the mobile base's mast behind and above the arm, looking at the table centre."""
    T = placement.T_world_base()
    pos = T[:3, :3] @ np.array([-0.15, -0.2, height]) + T[:3, 3]
    p = (float(pos[0]), float(pos[1]), float(pos[2]))
    la = (float(lookat[0]), float(lookat[1]), float(lookat[2]))
    return CameraSpec(pos=p, lookat=la, fovy_deg=55.0, name="cam")


def _quat_wxyz_yaw(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def build_sim_scene(
    spec: SceneSpec,
    *,
    placement: RobotPlacement | None = None,
    camera: CameraMode | CameraSpec = "static",
    physics: PhysicsConfig | None = None,
    resolution: tuple[int, int] = (640, 480),
    q_start: np.ndarray | None = None,
) -> SimScene:
    """The execution scene of ``spec`` with the arm at ``placement`` and the observation ``camera``."""
    placement = placement or RobotPlacement()
    phys = physics or PhysicsConfig()
    if isinstance(camera, CameraSpec):
        cam = camera
    elif camera == "static":
        cam = spec.camera
    elif camera == "robot":
        cam = robot_camera(placement)
    else:
        raise InvalidConfig(f"unknown camera mode {camera!r}; valid modes are static, robot or a CameraSpec")
    T_wb = placement.T_world_base()
    assets, body, acts, eq = panda_mjcf(
        base_pos=T_wb[:3, 3],
        base_quat_wxyz=_quat_wxyz_yaw(placement.yaw),
        finger_friction=phys.finger_friction,
        arm_kp=phys.arm_kp,
    )
    # the mobile base: a box under the arm base reaching the floor (visual + collision with nothing moving)
    bx, by, bz = T_wb[:3, 3]
    base_xml = (
        f'<body name="mobile_base" pos="{bx:.4f} {by:.4f} {bz - 0.4:.4f}">'
        '<geom name="mobile_base/box" type="box" pos="0 -0.06 0" size="0.2 0.14 0.398" rgba="0.2 0.22 0.25 1" '
        'contype="0" conaffinity="0"/></body>'
    )
    from ditto_core.scenes.mjcf import camera_xml

    viewer = camera_xml(
        CameraSpec(pos=(0.85, -1.05, 0.8), lookat=(0.0, -0.12, 0.08), fovy_deg=50.0, name=VIEWER_CAMERA)
    )
    extra_cam = ""
    if cam is not spec.camera:
        extra_cam = camera_xml(
            CameraSpec(pos=cam.pos, lookat=cam.lookat, up=cam.up, fovy_deg=cam.fovy_deg, name="live")
        )
    w, h = resolution
    xml = scene_to_mjcf(
        spec,
        extra_bodies_xml=base_xml + viewer + extra_cam + body,
        extra_assets_xml=assets,
        width=max(w, 640),
        height=max(h, 480),
    )
    option = (
        f'<option timestep="{phys.timestep}" gravity="0 0 -9.81" cone="elliptic" impratio="{phys.impratio}" '
        f'noslip_iterations="{phys.noslip_iterations}"/>'
    )
    xml = xml.replace('<option timestep="0.002" gravity="0 0 -9.81"/>', option, 1)
    if option not in xml:
        raise SimulationError("the scene MJCF has an unexpected <option> element; cannot set the physics options")
    xml = xml.replace("</mujoco>", f"<actuator>{acts}</actuator>\n<equality>{eq}</equality>\n</mujoco>", 1)
    if cam is not spec.camera:
        cam = CameraSpec(pos=cam.pos, lookat=cam.lookat, up=cam.up, fovy_deg=cam.fovy_deg, name="live")
    return SimScene(
        spec=spec, mjcf=xml, T_world_base=T_wb, camera=cam, q_start=np.array(Q_HOME if q_start is None else q_start)
    )
