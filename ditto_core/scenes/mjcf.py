"""Build a MuJoCo MJCF model from a :class:`SceneSpec` (and set its articulation state).

Names in the model: body ``<object name>``; geoms ``<object>/<part name or index>``; free joints
``<object>/free``; articulation joints ``<object>/joint``; the camera ``spec.camera.name`` (``cam``).
The world frame of the MJCF is the scene's world frame (table top at z = 0).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ditto_core.scenes.spec import CameraSpec, ObjectSpec, PartSpec, SceneSpec
from ditto_core.scenes.textures import texture_xml

__all__ = ["scene_to_mjcf", "camera_xml", "apply_scene_state", "geom_name", "joint_name"]


def _f(v: Sequence[float] | np.ndarray) -> str:
    return " ".join(f"{float(x):.10g}" for x in v)


def geom_name(obj: ObjectSpec, index: int) -> str:
    """MJCF geom name of ``obj.parts[index]``."""
    p = obj.parts[index]
    return f"{obj.name}/{p.name or index}"


def joint_name(obj: ObjectSpec) -> str:
    """MJCF joint name of the object's free joint or articulation."""
    return f"{obj.name}/joint" if obj.articulation is not None else f"{obj.name}/free"


def _volume(p: PartSpec) -> float:
    s = p.size
    if p.shape == "box":
        return 8 * s[0] * s[1] * s[2]
    if p.shape == "sphere":
        return 4 / 3 * np.pi * s[0] ** 3
    if p.shape == "cylinder":
        return np.pi * s[0] ** 2 * 2 * s[1]
    return np.pi * s[0] ** 2 * 2 * s[1] + 4 / 3 * np.pi * s[0] ** 3


def camera_xml(camera: CameraSpec) -> str:
    """A ``<camera>`` element placed as ``camera`` (MuJoCo looks along -z with +y up: OpenCV y flipped)."""
    T = camera.T_world_cam()
    x, y = T[:3, 0], -T[:3, 1]
    return (
        f'<camera name="{camera.name}" pos="{_f(camera.pos)}" xyaxes="{_f(x)} {_f(y)}" fovy="{camera.fovy_deg:.6g}"/>'
    )


def scene_to_mjcf(
    spec: SceneSpec,
    *,
    extra_bodies_xml: str = "",
    extra_assets_xml: str = "",
    camera: CameraSpec | None = None,
    width: int = 1280,
    height: int = 720,
    free_joints: bool = True,
    model_name: str | None = None,
) -> str:
    """The MJCF text of the scene.

    Args:
        spec: the scene.
        extra_bodies_xml: XML inserted into ``<worldbody>`` (a hand, a robot, extra cameras).
        extra_assets_xml: XML inserted into ``<asset>`` (meshes/materials that ``extra_bodies_xml`` uses).
        camera: the camera to add (default ``spec.camera``).
        width, height: the largest offscreen render size wanted (``<global offwidth offheight>``).
        free_joints: give movable manipulated/secondary bodies (``ObjectSpec.free``) a free joint; False
            makes every non-articulated body fixed (a purely kinematic scene: set poses with ``model.body_pos``).
        model_name: the ``<mujoco model>`` name (default ``ditto_<task>``).

    Returns:
        The MJCF document as a string; compile with ``mujoco.MjModel.from_xml_string``.
    """
    cam = camera or spec.camera
    assets: list[str] = []
    bodies: list[str] = []
    for obj in spec.objects:
        total_vol = sum(_volume(p) for p in obj.parts)
        geoms = []
        for i, p in enumerate(obj.parts):
            mat = f"mat/{obj.name}/{i}"
            big = obj.role == "static" and max(p.size) > 0.2
            # about 2.5 mm texels on objects, so the speckles stay visible at 640x480 (texture for flow/matching)
            n_tex = 64 if big else int(np.clip(2 * max(p.size) / 0.0025, 8, 128))
            tex = texture_xml(f"tex/{obj.name}/{i}", p.texture, p.rgba, kind="2d" if big else "cube", size=n_tex)
            if tex is not None:
                assets.append(tex)
                extra = ' texrepeat="6 6" texuniform="true"' if big else ""
                assets.append(
                    f'<material name="{mat}" texture="tex/{obj.name}/{i}" rgba="1 1 1 {p.rgba[3]:.3g}"{extra}'
                    ' specular="0.2" shininess="0.2"/>'
                )
            else:
                assets.append(f'<material name="{mat}" rgba="{_f(p.rgba)}" specular="0.2" shininess="0.2"/>')
            mass = ""
            if obj.role != "static":
                mass = f' mass="{obj.mass * _volume(p) / total_vol:.6g}"'
            geoms.append(
                f'<geom name="{geom_name(obj, i)}" type="{p.shape}" size="{_f(p.size)}" pos="{_f(p.pos)}" '
                f'quat="{_f(p.quat_wxyz)}" material="{mat}" friction="{obj.friction:.3g} 0.005 0.0001"{mass}/>'
            )
        joint = ""
        if obj.articulation is not None:
            a = obj.articulation
            joint = (
                f'<joint name="{joint_name(obj)}" type="{a.kind}" axis="{_f(a.axis)}" pos="{_f(a.anchor)}" '
                f'range="{_f(a.range)}" limited="true" damping="{a.damping:.3g}"/>'
            )
        elif free_joints and obj.free and obj.role != "static":
            joint = f'<freejoint name="{joint_name(obj)}"/>'
        bodies.append(
            f'<body name="{obj.name}" pos="{_f(obj.pos)}" quat="{_f(obj.quat_wxyz)}">{joint}'
            + "".join(geoms)
            + "</body>"
        )
    name = model_name or f"ditto_{spec.task}"
    nl = "\n    "
    return f"""<mujoco model="{name}">
  <compiler angle="radian"/>
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <visual>
    <global offwidth="{int(width)}" offheight="{int(height)}"/>
    <quality shadowsize="0"/>
    <map znear="0.01" zfar="20"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    {nl.join(assets)}
    {extra_assets_xml}
  </asset>
  <worldbody>
    <light name="key" pos="0.4 -0.6 1.6" dir="-0.25 0.35 -1" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <light name="fill" pos="-0.6 0.2 1.4" dir="0.4 -0.1 -1" diffuse="0.25 0.25 0.25" castshadow="false"/>
    {camera_xml(cam)}
    {nl.join(bodies)}
    {extra_bodies_xml}
  </worldbody>
</mujoco>
"""


def apply_scene_state(model: object, data: object, spec: SceneSpec) -> None:
    """Set the articulation joint values of ``spec`` into ``data.qpos`` (free bodies start at their pose).

    ``model``/``data``: a compiled ``mujoco.MjModel`` of :func:`scene_to_mjcf` and its ``MjData``.
    """
    import mujoco

    for obj in spec.objects:
        if obj.articulation is None:
            continue
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint_name(obj))
        if jid >= 0:
            data.qpos[model.jnt_qposadr[jid]] = obj.articulation.value  # type: ignore[attr-defined]
    mujoco.mj_forward(model, data)
