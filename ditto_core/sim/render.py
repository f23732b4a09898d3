"""RGB-D rendering of a MuJoCo camera as an OpenCV pinhole camera.

MuJoCo cameras look along their -z axis with +y up; the returned depth is the z-depth along the
optical axis in metres (MuJoCo's renderer linearises it), which is what OpenCV-style lifting needs.
Intrinsics: ``fx = fy = (H / 2) / tan(fovy / 2)``, principal point at the image centre with pixel
centres at integers (``cx = W / 2 - 0.5``).
"""

from __future__ import annotations

import os

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.errors import SimulationError
from ditto_core.scenes.spec import CameraSpec

__all__ = ["camera_intrinsics", "Renderer"]

os.environ.setdefault("MUJOCO_GL", "egl")


def camera_intrinsics(camera: CameraSpec, width: int, height: int) -> Intrinsics:
    """Intrinsics of ``camera`` rendered at ``width`` x ``height`` pixels."""
    f = camera.focal_px(height)
    return Intrinsics(f, f, width / 2 - 0.5, height / 2 - 0.5, int(width), int(height))


class Renderer:
    """An offscreen renderer for one model; ``rgbd(data, camera)`` -> (H, W, 3) uint8, (H, W) float32 m."""

    def __init__(self, model: object, width: int, height: int) -> None:
        import mujoco

        try:
            self._r = mujoco.Renderer(model, height=int(height), width=int(width))
        except Exception as exc:  # noqa: BLE001 - GL setup errors come in many types
            raise SimulationError(
                f"cannot create a {width}x{height} offscreen renderer (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {exc}"
            ) from exc
        self.width, self.height = int(width), int(height)

    def rgb(self, data: object, camera: str) -> np.ndarray:
        self._r.update_scene(data, camera=camera)
        return np.array(self._r.render(), dtype=np.uint8)

    def rgbd(self, data: object, camera: str) -> tuple[np.ndarray, np.ndarray]:
        self._r.update_scene(data, camera=camera)
        rgb = np.array(self._r.render(), dtype=np.uint8)
        self._r.enable_depth_rendering()
        self._r.update_scene(data, camera=camera)
        depth = np.array(self._r.render(), dtype=np.float32)
        self._r.disable_depth_rendering()
        depth[(depth <= 0) | (depth > 15.0)] = np.nan
        return rgb, depth

    def close(self) -> None:
        self._r.close()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
