"""The live observation of a physical scene: one rendered RGB-D frame plus the state to execute in.

``render_live_scene(task, seed)`` samples the task's scene (:func:`ditto_core.scenes.sample_scene`),
adds the robot (:func:`ditto_core.sim.scene.build_sim_scene`), parks the arm in its observation pose
(folded to the side, out of the camera's view) and renders the observation camera. The result's
``recording`` is a 1-frame :class:`~ditto_core.recording.Recording` **without masks**: the core warps
onto it exactly as onto an uploaded live image; nothing of the simulator's ground truth is passed on
to the loop except what a real robot knows too (its own kinematics and the camera extrinsics).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.recording import Recording
from ditto_core.scenes import load_scene_file, sample_scene
from ditto_core.scenes.spec import SceneSpec
from ditto_core.sim.render import Renderer, camera_intrinsics
from ditto_core.sim.scene import CameraMode, PhysicsConfig, RobotPlacement, SimScene, build_sim_scene

__all__ = ["LiveScene", "Q_OBSERVE", "Q_UNFOLD", "render_live_scene", "live_from_spec"]

# Arm folded to the robot's left, low, outside the observation camera's view.
Q_OBSERVE = np.array([1.57, 1.2, 0.0, -2.9, 0.0, 3.0, 0.785])
# From the observation pose the arm first lifts its upper arm, then swings to the ready pose.
Q_UNFOLD = np.array([1.57, -0.6, 0.0, -2.6, 0.0, 2.2, 0.785])


@dataclass(frozen=True)
class LiveScene:
    """A live observation and the physical scene it was rendered from.

    Attributes:
        task, seed: which scene.
        recording: 1 frame, rgb (H, W, 3) uint8, depth (H, W) float32 metres, no masks.
        sim: the execution scene (MJCF, arm base pose, camera, start configuration).
        T_world_cam: (4, 4) observation camera pose in the world, OpenCV axes.
        T_base_cam: (4, 4) camera in the arm base frame (the hand-eye calibration a real robot has).
    """

    task: str
    seed: int
    recording: Recording
    sim: SimScene
    T_world_cam: np.ndarray
    T_base_cam: np.ndarray

    @property
    def spec(self) -> SceneSpec:
        return self.sim.spec

    @property
    def intrinsics(self) -> Intrinsics:
        return self.recording.intrinsics


def live_from_spec(
    spec: SceneSpec,
    *,
    resolution: tuple[int, int] = (640, 480),
    camera: CameraMode = "static",
    placement: RobotPlacement | None = None,
    physics: PhysicsConfig | None = None,
) -> LiveScene:
    """Render the live observation of ``spec`` with the robot in its observation pose."""
    sim = build_sim_scene(
        spec, placement=placement, camera=camera, physics=physics, resolution=resolution, q_start=Q_OBSERVE
    )
    model, data = sim.compile()
    w, h = resolution
    with Renderer(model, w, h) as r:
        rgb, depth = r.rgbd(data, sim.camera.name)
    K = camera_intrinsics(sim.camera, w, h)
    rec = Recording.from_arrays(rgb[None], depth[None], K, source=f"sim:{spec.task}/seed{spec.seed}", layout="arrays")
    T_wc = sim.camera.T_world_cam()
    return LiveScene(
        task=spec.task,
        seed=spec.seed,
        recording=rec,
        sim=sim,
        T_world_cam=T_wc,
        T_base_cam=np.linalg.inv(sim.T_world_base) @ T_wc,
    )


def render_live_scene(
    task: str,
    seed: int,
    *,
    resolution: tuple[int, int] = (640, 480),
    scene_file: str | Path | None = None,
    camera: CameraMode = "static",
) -> LiveScene:
    """The live scene number ``seed`` of ``task`` (or read from ``scene_file``: scene.json / YAML).

    Live scene ``seed`` is ``sample_scene(task, live_scene_seed(seed))``: never one of the benchmark's
    demonstration scenes, so a run always imitates the demo in a different scene.
    """
    from ditto_core.sim.demo import live_scene_seed

    spec = load_scene_file(scene_file) if scene_file is not None else sample_scene(task, live_scene_seed(seed))
    if scene_file is None:
        from dataclasses import replace

        spec = replace(spec, seed=int(seed))
    return live_from_spec(spec, resolution=resolution, camera=camera)
