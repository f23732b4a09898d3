"""Offscreen MuJoCo rendering of a task scene with the demonstrator's hand: RGB, depth, segmentation.

Rendering is kinematic (poses are written into ``qpos``/``mocap``; no physics step). Shadows are off and
the renderer is closed explicitly (:meth:`SceneRenderer.close` or a ``with`` block). Set
``MUJOCO_GL=egl`` for headless machines.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditto_core.bench.hand import HAND_BODY, HandShape, hand_xml
from ditto_core.camera import Intrinsics
from ditto_core.errors import SimulationError
from ditto_core.scenes._se3 import mat_to_quat
from ditto_core.scenes.mjcf import apply_scene_state, joint_name, scene_to_mjcf
from ditto_core.scenes.spec import SceneSpec

__all__ = [
    "SceneRenderer",
    "Frame",
    "LABEL_BACKGROUND",
    "LABEL_OBJECT",
    "LABEL_SECONDARY",
    "LABEL_HAND",
    "add_depth_noise",
]

LABEL_BACKGROUND, LABEL_OBJECT, LABEL_SECONDARY, LABEL_HAND = 0, 1, 2, 3


@dataclass(frozen=True)
class Frame:
    """One rendered frame: rgb (H, W, 3) uint8, depth (H, W) float32 metres (noise-free, 0 = nothing),
    labels (H, W) uint8 (``LABEL_*``)."""

    rgb: np.ndarray
    depth: np.ndarray
    labels: np.ndarray


class SceneRenderer:
    """Renders ``spec`` (plus an optional hand) from the scene camera at ``width`` x ``height``."""

    def __init__(self, spec: SceneSpec, *, width: int, height: int, hand: HandShape | None = None) -> None:
        import mujoco

        self._mj = mujoco
        self.spec = spec
        self.width, self.height = int(width), int(height)
        xml = scene_to_mjcf(
            spec,
            extra_bodies_xml=hand_xml(hand) if hand else "",
            width=max(self.width, 64),
            height=max(self.height, 64),
        )
        try:
            self.model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as exc:  # MuJoCo reports XML errors as ValueError
            raise SimulationError(f"could not compile the {spec.task} scene: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        apply_scene_state(self.model, self.data, spec)
        self.cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, spec.camera.name)
        try:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        except Exception as exc:  # noqa: BLE001 - GL context failures have many types
            raise SimulationError(f"could not create an offscreen renderer (set MUJOCO_GL=egl?): {exc}") from exc
        # geom id -> label
        labels = np.zeros(self.model.ngeom + 1, dtype=np.uint8)
        roles = {o.name: o.role for o in spec.objects}
        for g in range(self.model.ngeom):
            body = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, int(self.model.geom_bodyid[g])) or ""
            if body == HAND_BODY:
                labels[g] = LABEL_HAND
            elif roles.get(body) == "manipulated":
                labels[g] = LABEL_OBJECT
            elif roles.get(body) == "secondary":
                labels[g] = LABEL_SECONDARY
        self._geom_label = labels
        obj = spec.manipulated
        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, joint_name(obj))
        self._obj_qadr = int(self.model.jnt_qposadr[jid]) if jid >= 0 else -1
        self._articulated = obj.articulation is not None
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, HAND_BODY)
        self._hand_mocap = int(self.model.body_mocapid[bid]) if bid >= 0 else -1

    @property
    def intrinsics(self) -> Intrinsics:
        """Pinhole intrinsics of the render (square pixels, principal point at the image centre)."""
        f = float(self.spec.camera.focal_px(self.height))
        return Intrinsics(f, f, self.width / 2 - 0.5, self.height / 2 - 0.5, self.width, self.height)

    def T_world_cam(self) -> np.ndarray:
        """(4, 4) camera pose in the world, OpenCV axes, as MuJoCo placed it."""
        T = np.eye(4)
        T[:3, :3] = self.data.cam_xmat[self.cam_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = self.data.cam_xpos[self.cam_id]
        return T

    def set_state(self, T_world_object: np.ndarray, T_world_hand: np.ndarray | None, joint_value: float | None) -> None:
        """Place the manipulated body (a free pose, or ``joint_value`` when articulated) and the hand."""
        if self._articulated:
            if joint_value is not None and self._obj_qadr >= 0:
                self.data.qpos[self._obj_qadr] = joint_value
        elif self._obj_qadr >= 0:
            self.data.qpos[self._obj_qadr : self._obj_qadr + 3] = T_world_object[:3, 3]
            self.data.qpos[self._obj_qadr + 3 : self._obj_qadr + 7] = mat_to_quat(T_world_object[:3, :3])
        if T_world_hand is not None and self._hand_mocap >= 0:
            self.data.mocap_pos[self._hand_mocap] = T_world_hand[:3, 3]
            self.data.mocap_quat[self._hand_mocap] = mat_to_quat(T_world_hand[:3, :3])
        self._mj.mj_kinematics(self.model, self.data)
        self._mj.mj_camlight(self.model, self.data)

    def body_pose(self, name: str) -> np.ndarray:
        """(4, 4) world pose of body ``name`` in the current state."""
        bid = self._mj.mj_name2id(self.model, self._mj.mjtObj.mjOBJ_BODY, name)
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[bid].reshape(3, 3)
        T[:3, 3] = self.data.xpos[bid]
        return T

    def render(self) -> Frame:
        r = self._renderer
        r.update_scene(self.data, camera=self.cam_id)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        r.update_scene(self.data, camera=self.cam_id)
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        r.update_scene(self.data, camera=self.cam_id)
        seg = r.render()
        r.disable_segmentation_rendering()
        ids, types = seg[..., 0], seg[..., 1]
        is_geom = (types == int(self._mj.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
        labels = np.where(is_geom, self._geom_label[np.clip(ids, 0, len(self._geom_label) - 1)], 0).astype(np.uint8)
        depth[depth >= 19.0] = 0.0  # nothing hit (zfar)
        return Frame(rgb, depth, labels)

    def close(self) -> None:
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None  # type: ignore[assignment]

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def add_depth_noise(
    depth: np.ndarray, rng: np.random.Generator, *, k: float = 0.0018, edge_dropout: float = 0.6, holes: int = 5
) -> np.ndarray:
    """Stereo-like depth corruption: Gaussian noise with sigma = k z² (metres), dropouts at depth edges
    (NaN, with probability ``edge_dropout``) and ``holes`` random elliptic holes (0). Input (H, W) float32
    metres (0 = invalid); returns a new (H, W) float32 array."""
    import cv2

    d = depth.astype(np.float32).copy()
    valid = d > 0
    h, w = d.shape
    noise = rng.standard_normal((h, w)).astype(np.float32)
    # a little spatial correlation, as in block-matching stereo
    noise = cv2.GaussianBlur(noise, (3, 3), 0.8) * 1.6
    d = np.where(valid, d + k * d * d * noise, 0.0).astype(np.float32)
    gx = np.abs(cv2.Sobel(depth, cv2.CV_32F, 1, 0, ksize=3)) / 8
    gy = np.abs(cv2.Sobel(depth, cv2.CV_32F, 0, 1, ksize=3)) / 8
    edges = ((gx + gy) > 0.015).astype(np.uint8)
    edges = cv2.dilate(edges, np.ones((3, 3), np.uint8)).astype(bool)
    d[edges & (rng.uniform(size=(h, w)) < edge_dropout)] = np.nan
    scale = max(w / 640, 0.25)
    for _ in range(int(rng.integers(0, holes + 1))):
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        ax = (max(1, int(rng.uniform(2, 10) * scale)), max(1, int(rng.uniform(2, 10) * scale)))
        m = np.zeros((h, w), np.uint8)
        cv2.ellipse(m, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        d[m.astype(bool)] = 0.0
    d[~valid] = np.nan
    return d
