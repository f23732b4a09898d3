"""Task scene geometry of the ten DITTO tasks, shared by the benchmark renderer and the robot simulator.

Quick use::

    from ditto_core.scenes import TASKS, sample_scene, scene_to_mjcf
    spec = sample_scene("coke_tray", seed=3)          # SceneSpec: objects, camera, goal
    xml = scene_to_mjcf(spec, extra_bodies_xml=robot_xml)
    model = mujoco.MjModel.from_xml_string(xml)

See :mod:`ditto_core.scenes.spec` for frames and units (world = table-top centre, z up, metres,
quaternions ``wxyz``).
"""

from ditto_core.scenes.mjcf import apply_scene_state, camera_xml, geom_name, joint_name, scene_to_mjcf
from ditto_core.scenes.spec import (
    ArticulationSpec,
    CameraSpec,
    GoalSpec,
    ObjectSpec,
    PartSpec,
    Role,
    SceneSpec,
    Shape,
    dump_scene_file,
    load_scene_file,
)
from ditto_core.scenes.tasks import TASK_DESCRIPTIONS, TASKS, check_task, sample_scene
from ditto_core.scenes.textures import TEXTURES

__all__ = [
    "TASKS",
    "TASK_DESCRIPTIONS",
    "TEXTURES",
    "ArticulationSpec",
    "CameraSpec",
    "GoalSpec",
    "ObjectSpec",
    "PartSpec",
    "Role",
    "SceneSpec",
    "Shape",
    "apply_scene_state",
    "camera_xml",
    "check_task",
    "dump_scene_file",
    "geom_name",
    "joint_name",
    "load_scene_file",
    "sample_scene",
    "scene_to_mjcf",
]
