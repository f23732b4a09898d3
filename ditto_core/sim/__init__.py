"""Simulated execution: the ten tasks as physical scenes with the Panda, the loop, outcomes, videos.

``render_live_scene(task, seed)`` -> :class:`LiveScene` (a 1-frame Recording to warp onto + the scene);
``run_on_robot(warped, scene, out_dir=...)`` -> :class:`~ditto_core.documents.RunDocument`.
"""

from ditto_core.sim.live import LiveScene, render_live_scene
from ditto_core.sim.run import RunConfig, run_on_robot
from ditto_core.sim.scene import PhysicsConfig, RobotPlacement, SimScene, build_sim_scene

__all__ = [
    "LiveScene",
    "PhysicsConfig",
    "RobotPlacement",
    "RunConfig",
    "SimScene",
    "build_sim_scene",
    "render_live_scene",
    "run_on_robot",
]
