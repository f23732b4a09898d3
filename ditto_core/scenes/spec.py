"""Scene description dataclasses: the geometry of one task scene, independent of any renderer.

Frames: the **world frame** has its origin at the centre of the table top, +x to the right as seen
from the default camera, +y away from the camera, +z up; the table top surface is ``z = 0``. Units:
metres, kilograms. Quaternions are ``wxyz`` (MuJoCo's order).

An :class:`ObjectSpec` is one rigid body made of one or more primitive :class:`PartSpec` geoms
(placed in the body frame). A scene is a tuple of objects with roles (``manipulated``, ``secondary``,
``static``), a default camera, and a :class:`GoalSpec` that says what "task done" means.
Articulated objects (drawer, cabinet door) are the *moving* body (role ``manipulated``) with an
:class:`ArticulationSpec`; the fixed carcass is a separate ``static`` object.
"""

from __future__ import annotations

import functools
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from ditto_core.errors import InvalidConfig
from ditto_core.scenes._se3 import pose, quat_to_mat

__all__ = [
    "Shape",
    "Role",
    "PartSpec",
    "ArticulationSpec",
    "ObjectSpec",
    "CameraSpec",
    "GoalSpec",
    "SceneSpec",
    "load_scene_file",
    "dump_scene_file",
]

Shape = Literal["box", "cylinder", "sphere", "capsule"]
Role = Literal["manipulated", "secondary", "static"]
SHAPES: tuple[str, ...] = ("box", "cylinder", "sphere", "capsule")
ROLES: tuple[str, ...] = ("manipulated", "secondary", "static")


@dataclass(frozen=True)
class PartSpec:
    """One primitive geom of an object, in the object's body frame.

    ``size`` follows MuJoCo: box = 3 half-extents; cylinder / capsule = (radius, half-length along local
    z); sphere = (radius,). ``texture`` names a procedural texture of :mod:`ditto_core.scenes.textures`
    (``"flat"`` for none). ``name`` is optional; ``"handle"`` marks the graspable handle of an articulated body.
    """

    shape: Shape
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    texture: str = "noise"
    name: str = ""

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise InvalidConfig(f"unknown part shape {self.shape!r}; valid shapes are {', '.join(SHAPES)}")
        need = {"box": 3, "cylinder": 2, "capsule": 2, "sphere": 1}[self.shape]
        if len(self.size) != need or min(self.size) <= 0:
            raise InvalidConfig(f"a {self.shape} part needs {need} positive size values, got {self.size}")

    @property
    def T_body_part(self) -> np.ndarray:
        """(4, 4) pose of the part in the body frame."""
        return pose(self.pos, self.quat_wxyz)


@dataclass(frozen=True)
class ArticulationSpec:
    """A one-degree-of-freedom joint between the world (carcass) and the moving body.

    ``axis`` and ``anchor`` are in the moving body's frame at joint value 0 (MuJoCo ``<joint axis pos>``);
    ``range`` is the joint range (metres for ``slide``, radians for ``hinge``); ``value`` the joint value of
    this scene (0 = closed). ``handle`` names the part to grasp.
    """

    kind: Literal["slide", "hinge"]
    axis: tuple[float, float, float]
    anchor: tuple[float, float, float] = (0.0, 0.0, 0.0)
    range: tuple[float, float] = (0.0, 0.3)
    value: float = 0.0
    handle: str = "handle"
    damping: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("slide", "hinge"):
            raise InvalidConfig(f"unknown articulation kind {self.kind!r}; valid kinds are slide, hinge")

    def T_body0_body(self, value: float) -> np.ndarray:
        """(4, 4) motion of the moving body at joint ``value``, expressed in its frame at value 0."""
        a = np.asarray(self.axis, dtype=np.float64)
        a = a / np.linalg.norm(a)
        T = np.eye(4)
        if self.kind == "slide":
            T[:3, 3] = a * value
            return T
        c = np.asarray(self.anchor, dtype=np.float64)
        K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        R = np.eye(3) + np.sin(value) * K + (1 - np.cos(value)) * K @ K
        T[:3, :3] = R
        T[:3, 3] = c - R @ c
        return T


@dataclass(frozen=True)
class ObjectSpec:
    """One rigid body of a scene.

    Attributes:
        name: unique body name (also the MJCF body name).
        role: ``manipulated`` (the demonstration moves it), ``secondary`` (the target: tray, cup, peg...)
            or ``static`` (table, wall, carcass).
        parts: primitive geoms in the body frame.
        pos, quat_wxyz: body pose in the world frame (for articulated bodies: at joint value 0).
        mass: kilograms (spread over the parts by volume in MJCF); friction: sliding friction coefficient.
        free: a free joint in physical scenes (ignored for static and articulated bodies).
        articulation: the joint of an articulated body, or None.
    """

    name: str
    role: Role
    parts: tuple[PartSpec, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    mass: float = 0.1
    friction: float = 0.8
    free: bool = True
    articulation: ArticulationSpec | None = None

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise InvalidConfig(f"unknown object role {self.role!r}; valid roles are {', '.join(ROLES)}")
        if not self.parts:
            raise InvalidConfig(f"object {self.name!r} has no parts")

    @property
    def shape(self) -> str:
        """The part shape for single-part objects, ``"composite"`` otherwise."""
        return self.parts[0].shape if len(self.parts) == 1 else "composite"

    @property
    def size(self) -> tuple[float, ...]:
        """The MuJoCo size of a single-part object; the half-extents of the local bounding box otherwise."""
        if len(self.parts) == 1:
            return self.parts[0].size
        lo, hi = self.local_bounds()
        return tuple(float(x) for x in (hi - lo) / 2)

    @property
    def T_world_body(self) -> np.ndarray:
        """(4, 4) body pose in the world frame (articulated: including the joint value)."""
        T = pose(self.pos, self.quat_wxyz)
        if self.articulation is not None:
            T = T @ self.articulation.T_body0_body(self.articulation.value)
        return T

    def part(self, name: str) -> PartSpec:
        for p in self.parts:
            if p.name == name:
                return p
        raise InvalidConfig(f"object {self.name!r} has no part named {name!r}")

    def surface_points(self, n: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """(n, 3) float64 points sampled uniformly-ish on the parts' surfaces, body frame, metres.

        Points of a part that lie inside another part are kept (composites overlap little).
        """
        rng = rng or np.random.default_rng(0)
        areas = np.array([_part_area(p) for p in self.parts])
        counts = rng.multinomial(n, areas / areas.sum())
        pts = [_sample_part(p, int(k), rng) for p, k in zip(self.parts, counts, strict=True) if k > 0]
        return np.concatenate(pts, axis=0)

    def surface_distance(self, points_body: np.ndarray) -> np.ndarray:
        """(N,) unsigned distance in metres from (N, 3) body-frame points to the nearest part surface."""
        p = np.asarray(points_body, dtype=np.float64).reshape(-1, 3)
        d = np.stack([np.abs(_part_sdf(part, p)) for part in self.parts], axis=0)
        return d.min(axis=0)

    def yaw_symmetries(self, *, step_deg: float = 5.0, tol_m: float = 0.003) -> np.ndarray:
        """Turns about the body's own z axis (radians, 0 first) that map its surface onto itself.

        A cylinder or ball gives every ``step_deg``; a cup of twelve staves every 30 deg; a box 0 and 180 deg
        (and 90/270 deg when square). A turn counts when every turned surface sample lies within ``tol_m``
        of the surface. An articulated body has none: its joint fixes which way it moves. Such turns cannot be
        observed and change nothing physically, so ground-truth comparisons take the smallest error over them.
        """
        return _yaw_symmetries(self, step_deg, tol_m).copy()

    def symmetric_poses(self, T_frame_body: np.ndarray) -> np.ndarray:
        """(K, 4, 4) poses indistinguishable from ``T_frame_body`` (4, 4): the body turned about its own z axis by
        each of :meth:`yaw_symmetries` (the first is ``T_frame_body`` itself)."""
        turns = self.yaw_symmetries()
        R = np.zeros((len(turns), 4, 4))
        R[:, 0, 0] = R[:, 1, 1] = np.cos(turns)
        R[:, 0, 1], R[:, 1, 0] = -np.sin(turns), np.sin(turns)
        R[:, 2, 2] = R[:, 3, 3] = 1.0
        return np.einsum("ij,kjl->kil", np.asarray(T_frame_body, dtype=np.float64), R)

    def local_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds ``(lo, hi)`` (3,) of the body in its own frame, metres."""
        pts = self.surface_points(400, np.random.default_rng(1))
        return pts.min(axis=0), pts.max(axis=0)


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera looking from ``pos`` at ``lookat`` (world frame), vertical field of view in degrees."""

    pos: tuple[float, float, float] = (0.0, -0.56, 0.46)
    lookat: tuple[float, float, float] = (0.0, 0.04, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fovy_deg: float = 42.5
    name: str = "cam"

    def T_world_cam(self) -> np.ndarray:
        """(4, 4) camera pose in the world with **OpenCV** axes (+z forward, +y down)."""
        p = np.asarray(self.pos, dtype=np.float64)
        z = np.asarray(self.lookat, dtype=np.float64) - p
        z /= np.linalg.norm(z)
        x = np.cross(z, np.asarray(self.up, dtype=np.float64))
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, p
        return T

    def focal_px(self, height: int) -> float:
        """Focal length in pixels (fx = fy) for an image ``height`` pixels high."""
        return 0.5 * height / np.tan(np.deg2rad(self.fovy_deg) / 2)


GoalKind = Literal["place_in", "upright", "on_peg", "insert", "pour", "slide_open", "hinge_open"]


@dataclass(frozen=True)
class GoalSpec:
    """What completing the task means, for demo motions and for success checks in simulation.

    ``kind``: ``place_in`` / ``on_peg`` / ``insert``: the manipulated body ends at ``T_secondary_object``
    (4x4 nested list, pose in the secondary's frame) within the tolerances; ``upright``: the body's local
    ``axis`` ends parallel to world +z; ``pour``: the body's local ``axis`` tilts by >= ``angle`` rad while
    its centre is above the secondary; ``slide_open`` / ``hinge_open``: the joint value reaches ``value``.
    """

    kind: GoalKind
    T_secondary_object: list[list[float]] | None = None
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    angle: float = 0.0
    value: float = 0.0
    tol_pos: float = 0.03
    tol_rot: float = 0.35


@dataclass(frozen=True)
class SceneSpec:
    """One task scene: objects, camera and goal. ``seed`` is the sampling seed that produced it."""

    task: str
    seed: int
    objects: tuple[ObjectSpec, ...]
    goal: GoalSpec
    camera: CameraSpec = field(default_factory=CameraSpec)
    description: str = ""

    def __post_init__(self) -> None:
        names = [o.name for o in self.objects]
        if len(set(names)) != len(names):
            raise InvalidConfig(f"object names must be unique, got {names}")
        if sum(o.role == "manipulated" for o in self.objects) != 1:
            raise InvalidConfig(f"a scene needs exactly one manipulated object, got {names}")

    @property
    def manipulated(self) -> ObjectSpec:
        return next(o for o in self.objects if o.role == "manipulated")

    @property
    def secondary(self) -> ObjectSpec | None:
        return next((o for o in self.objects if o.role == "secondary"), None)

    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise InvalidConfig(f"scene {self.task!r} has no object {name!r}; objects: {[o.name for o in self.objects]}")

    def with_object(self, obj: ObjectSpec) -> SceneSpec:
        """A copy with the object of the same name replaced."""
        return replace(self, objects=tuple(obj if o.name == obj.name else o for o in self.objects))

    def to_dict(self) -> dict[str, Any]:
        return _plain(asdict(self))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SceneSpec:
        try:
            objects = tuple(_object_from_dict(o) for o in d["objects"])
            goal = GoalSpec(**_tuples(d["goal"], keep=("T_secondary_object",)))
            camera = CameraSpec(**_tuples(d.get("camera", {})))
            return cls(
                task=str(d["task"]),
                seed=int(d.get("seed", 0)),
                objects=objects,
                goal=goal,
                camera=camera,
                description=str(d.get("description", "")),
            )
        except (KeyError, TypeError) as exc:
            raise InvalidConfig(f"malformed scene description: {exc}") from exc


def _object_from_dict(d: dict[str, Any]) -> ObjectSpec:
    d = dict(d)
    parts = tuple(PartSpec(**_tuples(p)) for p in d.pop("parts"))
    art = d.pop("articulation", None)
    return ObjectSpec(parts=parts, articulation=ArticulationSpec(**_tuples(art)) if art else None, **_tuples(d))


def _tuples(d: dict[str, Any], keep: tuple[str, ...] = ()) -> dict[str, Any]:
    return {k: (tuple(v) if isinstance(v, list) and k not in keep else v) for k, v in d.items()}


def _plain(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def load_scene_file(path: str | Path) -> SceneSpec:
    """Read a scene from ``scene.json`` or a YAML file (``.yaml``/``.yml``)."""
    p = Path(path)
    if not p.is_file():
        raise InvalidConfig(f"scene file {p} does not exist")
    text = p.read_text()
    try:
        d = yaml.safe_load(text) if p.suffix in (".yaml", ".yml") else json.loads(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise InvalidConfig(f"scene file {p} is not valid {p.suffix or 'JSON'}: {exc}") from exc
    if not isinstance(d, dict):
        raise InvalidConfig(f"scene file {p} must hold a mapping, got {type(d).__name__}")
    return SceneSpec.from_dict(d)


def dump_scene_file(spec: SceneSpec, path: str | Path) -> Path:
    """Write ``spec`` as JSON (or YAML for ``.yaml``/``.yml``); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    d = spec.to_dict()
    if p.suffix in (".yaml", ".yml"):
        p.write_text(yaml.safe_dump(d, sort_keys=False))
    else:
        p.write_text(json.dumps(d, indent=1))
    return p


# ---------------------------------------------------------------------------------------------
# primitive geometry: areas, surface sampling, signed distance (part frame: MuJoCo conventions)


@functools.lru_cache(maxsize=128)
def _yaw_symmetries(obj: ObjectSpec, step_deg: float, tol_m: float) -> np.ndarray:
    if obj.articulation is not None:
        return np.zeros(1)
    pts = obj.surface_points(600, np.random.default_rng(3))
    keep = [0.0]
    for deg in np.arange(step_deg, 360.0, step_deg):
        a = np.radians(deg)
        R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        if float(obj.surface_distance(pts @ R.T).max()) <= tol_m:
            keep.append(float(a))
    return np.asarray(keep)


def _part_area(p: PartSpec) -> float:
    s = p.size
    if p.shape == "box":
        return 8 * (s[0] * s[1] + s[1] * s[2] + s[0] * s[2])
    if p.shape == "cylinder":
        return 2 * np.pi * s[0] * 2 * s[1] + 2 * np.pi * s[0] ** 2
    if p.shape == "capsule":
        return 2 * np.pi * s[0] * 2 * s[1] + 4 * np.pi * s[0] ** 2
    return 4 * np.pi * s[0] ** 2


def _sample_part(p: PartSpec, n: int, rng: np.random.Generator) -> np.ndarray:
    s = np.asarray(p.size)
    if p.shape == "box":
        faces = np.array([s[1] * s[2], s[1] * s[2], s[0] * s[2], s[0] * s[2], s[0] * s[1], s[0] * s[1]])
        f = rng.choice(6, size=n, p=faces / faces.sum())
        q = rng.uniform(-1, 1, size=(n, 3)) * s
        ax = f // 2
        q[np.arange(n), ax] = np.where(f % 2 == 0, 1, -1) * s[ax]
    elif p.shape == "sphere":
        v = rng.normal(size=(n, 3))
        q = v / np.linalg.norm(v, axis=1, keepdims=True) * s[0]
    else:
        r, h = s
        cap = 2 * np.pi * r**2 if p.shape == "cylinder" else 4 * np.pi * r**2
        side = 2 * np.pi * r * 2 * h
        on_side = rng.uniform(size=n) < side / (side + cap)
        th = rng.uniform(0, 2 * np.pi, size=n)
        q = np.zeros((n, 3))
        if p.shape == "cylinder":
            rad = np.where(on_side, r, r * np.sqrt(rng.uniform(size=n)))
            q[:, 0], q[:, 1] = rad * np.cos(th), rad * np.sin(th)
            q[:, 2] = np.where(on_side, rng.uniform(-h, h, size=n), np.where(rng.uniform(size=n) < 0.5, h, -h))
        else:
            v = rng.normal(size=(n, 3))
            v = v / np.linalg.norm(v, axis=1, keepdims=True) * r
            v[:, 2] += np.where(v[:, 2] >= 0, h, -h)
            side_pts = np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(-h, h, size=n)], axis=1)
            q = np.where(on_side[:, None], side_pts, v)
    T = p.T_body_part
    return q @ T[:3, :3].T + T[:3, 3]


def _part_sdf(p: PartSpec, points_body: np.ndarray) -> np.ndarray:
    R = quat_to_mat(p.quat_wxyz)
    q = (points_body - np.asarray(p.pos)) @ R  # into the part frame
    s = np.asarray(p.size)
    if p.shape == "box":
        d = np.abs(q) - s
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
    if p.shape == "sphere":
        return np.linalg.norm(q, axis=1) - s[0]
    r, h = s
    if p.shape == "capsule":
        qz = np.clip(q[:, 2], -h, h)
        return np.linalg.norm(q - np.stack([0 * qz, 0 * qz, qz], axis=1), axis=1) - r
    d = np.stack([np.linalg.norm(q[:, :2], axis=1) - r, np.abs(q[:, 2]) - h], axis=1)
    return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
