"""Rendered demonstrations are physically possible: the carried object passes over a container's walls."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.bench.motion import plan_demo
from ditto_core.scenes import sample_scene


@pytest.mark.parametrize("task", ["cleanup_box", "coke_tray", "sponge_tray"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_object_never_passes_through_the_container_wall(task: str, seed: int) -> None:
    spec = sample_scene(task, seed)
    assert spec.secondary is not None
    motion = plan_demo(spec, np.random.default_rng(seed))
    sec = spec.secondary
    T_sw = np.linalg.inv(sec.T_world_body)
    lo, hi = sec.local_bounds()
    wall_top = float(sec.T_world_body[2, 3] + hi[2])
    obj_pts = spec.manipulated.surface_points(300, np.random.default_rng(0))
    over_wall = 0
    for T in motion.T_world_object:
        pts = (T[:3, :3] @ obj_pts.T).T + T[:3, 3]  # world
        loc = (T_sw[:3, :3] @ pts.T).T + T_sw[:3, 3]  # container frame
        # object points inside the container's outer footprint but not inside its inner opening (1 cm walls)
        inside_outer = (np.abs(loc[:, 0]) <= hi[0]) & (np.abs(loc[:, 1]) <= hi[1])
        inside_inner = (np.abs(loc[:, 0]) <= hi[0] - 0.012) & (np.abs(loc[:, 1]) <= hi[1] - 0.012)
        on_wall = inside_outer & ~inside_inner
        if on_wall.any():
            over_wall += 1
            assert pts[on_wall, 2].min() >= wall_top - 1e-6, "the object cuts through the container's wall"
    assert over_wall > 0  # the path does cross the rim
