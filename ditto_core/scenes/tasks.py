"""The ten DITTO tasks (paper appendix, task list) as sampled scenes.

``sample_scene(task, seed)`` draws the initial poses of the manipulated and the secondary object
(position on the table, yaw; the carcass pose for the articulated tasks) from a seeded generator,
so the same ``(task, seed)`` always gives the same scene. Dimensions follow the real objects.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ditto_core.errors import InvalidConfig
from ditto_core.scenes._se3 import axis_angle_quat, mat_to_quat, quat_mul, rot_y, rot_z
from ditto_core.scenes.spec import ArticulationSpec, CameraSpec, GoalSpec, ObjectSpec, PartSpec, SceneSpec

__all__ = ["TASKS", "TASK_DESCRIPTIONS", "sample_scene", "check_task"]

TASKS: tuple[str, ...] = (
    "coke_tray",
    "sponge_tray",
    "tennisball",
    "cleanup_box",
    "paperroll",
    "hanoi_ring",
    "plug_charger",
    "pour_cup",
    "drawer_open",
    "cabinet_open",
)

TASK_DESCRIPTIONS: dict[str, str] = {
    "coke_tray": "pick a coke can and place it on a kitchen tray (pick and place)",
    "sponge_tray": "pick a sponge and place it on a kitchen tray (pick and place)",
    "tennisball": "pick a tennis ball and drop it into a cup (pick and place)",
    "cleanup_box": "pick a cardboard box and put it into a storage box (pick and place)",
    "paperroll": "re-orient a lying paper-towel roll upright (re-orienting)",
    "hanoi_ring": "put a Hanoi-tower ring onto a wooden peg (insertion)",
    "plug_charger": "plug a phone charger into a socket bar (insertion)",
    "pour_cup": "tilt a mug over a gray bowl (pouring)",
    "drawer_open": "pull a drawer open by its handle (articulated, slide joint)",
    "cabinet_open": "open a cabinet door by its handle (articulated, hinge joint)",
}

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
_I: Quat = (1.0, 0.0, 0.0, 0.0)


def check_task(task: str) -> str:
    """Return ``task`` or raise :class:`InvalidConfig` listing the valid names."""
    if task not in TASKS:
        raise InvalidConfig(f"unknown task {task!r}; valid tasks are {', '.join(TASKS)}")
    return task


def _q(R: np.ndarray) -> Quat:
    q = mat_to_quat(R)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _yaw(a: float) -> Quat:
    q = axis_angle_quat((0, 0, 1), a)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _v(*x: float) -> Vec3:
    return (float(x[0]), float(x[1]), float(x[2]))


def _box(hx: float, hy: float, hz: float, pos: Vec3 = (0, 0, 0), rgba=(0.7, 0.7, 0.7, 1), tex="noise", name="", q=_I):
    return PartSpec("box", (hx, hy, hz), _v(*pos), q, tuple(rgba), tex, name)  # type: ignore[arg-type]


def _cyl(r: float, hh: float, pos: Vec3 = (0, 0, 0), rgba=(0.7, 0.7, 0.7, 1), tex="noise", name="", q=_I):
    return PartSpec("cylinder", (r, hh), _v(*pos), q, tuple(rgba), tex, name)  # type: ignore[arg-type]


def _ring_walls(radius: float, thickness: float, hh: float, z: float, n: int, rgba, tex: str) -> list[PartSpec]:
    """A polygonal wall (n boxes) around the local z axis: the side of a cup, bowl or ring."""
    parts = []
    half_len = radius * np.tan(np.pi / n) + thickness / 2
    for i in range(n):
        a = 2 * np.pi * i / n
        parts.append(
            _box(thickness / 2, half_len, hh, (radius * np.cos(a), radius * np.sin(a), z), rgba, tex, q=_yaw(a))
        )
    return parts


def _static_room() -> list[ObjectSpec]:
    table = ObjectSpec(
        "table", "static", (_box(0.75, 0.55, 0.02, (0, 0.1, -0.02), (0.62, 0.47, 0.32, 1), "wood"),), free=False
    )
    wall = ObjectSpec(
        "wall", "static", (_box(1.5, 0.01, 0.8, (0, 0.66, 0.5), (0.82, 0.82, 0.78, 1), "fine"),), free=False
    )
    return [table, wall]


def _tray(pos: Vec3, yaw: float) -> ObjectSpec:
    c = (0.35, 0.45, 0.6, 1.0)
    hx, hy, t, hh = 0.16, 0.11, 0.006, 0.015
    parts = [
        _box(hx, hy, 0.004, (0, 0, 0.004), c, "checker"),
        _box(t, hy, hh, (hx - t, 0, hh), c, "noise"),
        _box(t, hy, hh, (-hx + t, 0, hh), c, "noise"),
        _box(hx, t, hh, (0, hy - t, hh), c, "noise"),
        _box(hx, t, hh, (0, -hy + t, hh), c, "noise"),
    ]
    return ObjectSpec("tray", "secondary", tuple(parts), pos, _yaw(yaw), mass=0.4)


def _goal_place(pos: Vec3, **kw: float) -> GoalSpec:
    T = np.eye(4)
    T[:3, 3] = pos
    return GoalSpec("place_in", T.tolist(), **kw)  # type: ignore[arg-type]


def _sample_two(rng: np.random.Generator, box_a, box_b, min_dist: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample two xy positions in the boxes ((xmin, xmax), (ymin, ymax)) at least ``min_dist`` apart."""
    for _ in range(200):
        a = np.array([rng.uniform(*box_a[0]), rng.uniform(*box_a[1])])
        b = np.array([rng.uniform(*box_b[0]), rng.uniform(*box_b[1])])
        if np.linalg.norm(a - b) >= min_dist:
            return a, b
    raise AssertionError("could not sample non-overlapping object positions")


# Left/right placement regions of the table (x, y) for the object and the secondary object.
_LEFT = ((-0.23, -0.07), (-0.1, 0.08))
_RIGHT = ((0.07, 0.21), (-0.04, 0.12))


def _coke_tray(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    a, b = _sample_two(rng, _LEFT, _RIGHT, 0.28)
    can = ObjectSpec(
        "can",
        "manipulated",
        (
            _cyl(0.033, 0.052, (0, 0, 0), (0.78, 0.06, 0.08, 1), "label"),
            _cyl(0.03, 0.009, (0, 0, 0.0575), (0.75, 0.75, 0.78, 1), "fine"),
            _cyl(0.03, 0.006, (0, 0, -0.0545), (0.75, 0.75, 0.78, 1), "fine"),
            _box(0.014, 0.002, 0.022, (0, -0.032, 0.005), (0.95, 0.95, 0.95, 1), "checker", name="logo"),
        ),
        _v(a[0], a[1], 0.0605),
        _yaw(rng.uniform(-0.7, 0.7)),  # the logo faces the camera, as a person puts a can down
        mass=0.35,
    )
    tray = _tray(_v(b[0], b[1], 0.0), rng.uniform(-0.4, 0.4))
    return [can, tray], _goal_place(_v(0.0, 0.0, 0.008 + 0.0605))


def _sponge_tray(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    a, b = _sample_two(rng, _LEFT, _RIGHT, 0.28)
    sponge = ObjectSpec(
        "sponge",
        "manipulated",
        (
            _box(0.047, 0.032, 0.014, (0, 0, -0.004), (0.95, 0.8, 0.15, 1), "noise"),
            _box(0.047, 0.032, 0.004, (0, 0, 0.014), (0.15, 0.55, 0.2, 1), "noise"),
        ),
        _v(a[0], a[1], 0.018),
        _yaw(rng.uniform(-0.6, 0.6)),
        mass=0.03,
    )
    tray = _tray(_v(b[0], b[1], 0.0), rng.uniform(-0.4, 0.4))
    return [sponge, tray], _goal_place(_v(0.0, 0.0, 0.008 + 0.018))


def _tennisball(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    a, b = _sample_two(rng, _LEFT, _RIGHT, 0.2)
    ball = ObjectSpec(
        "ball",
        "manipulated",
        (PartSpec("sphere", (0.033,), (0, 0, 0), _I, (0.78, 0.9, 0.2, 1), "checker"),),
        _v(a[0], a[1], 0.033),
        _yaw(rng.uniform(-0.8, 0.8)),
        mass=0.058,
    )
    c = (0.9, 0.9, 0.92, 1.0)
    parts = [_cyl(0.05, 0.004, (0, 0, 0.004), c, "fine"), *_ring_walls(0.047, 0.006, 0.032, 0.032, 12, c, "checker")]
    cup = ObjectSpec("cup", "secondary", tuple(parts), _v(b[0], b[1], 0.0), _yaw(rng.uniform(-0.6, 0.6)), mass=0.2)
    return [ball, cup], _goal_place(_v(0.0, 0.0, 0.008 + 0.033), tol_rot=np.pi)


def _cleanup_box(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    a, b = _sample_two(rng, _LEFT, ((0.1, 0.24), (0.0, 0.14)), 0.3)
    box = ObjectSpec(
        "box",
        "manipulated",
        (_box(0.05, 0.038, 0.032, (0, 0, 0), (0.72, 0.55, 0.35, 1), "label"),),
        _v(a[0], a[1], 0.032),
        _yaw(rng.uniform(-0.7, 0.7)),
        mass=0.1,
    )
    c = (0.3, 0.32, 0.36, 1.0)
    hx, hy, t, hh = 0.12, 0.1, 0.006, 0.035
    parts = [
        _box(hx, hy, 0.004, (0, 0, 0.004), c, "noise"),
        _box(t, hy, hh, (hx - t, 0, hh), c, "checker"),
        _box(t, hy, hh, (-hx + t, 0, hh), c, "checker"),
        _box(hx, t, hh, (0, hy - t, hh), c, "checker"),
        _box(hx, t, hh, (0, -hy + t, hh), c, "checker"),
    ]
    storage = ObjectSpec("storage_box", "secondary", tuple(parts), _v(b[0], b[1], 0.0), _yaw(rng.uniform(-0.4, 0.4)))
    return [box, storage], _goal_place(_v(0.0, 0.0, 0.008 + 0.032))


# The paper's object is a paper-towel roll (Table IV) that its Panda picked up (Sec. IV-E). A full roll is
# ~11 cm across, wider than the Panda hand's 8 cm stroke, and a solid 11 cm cylinder offers no antipodal
# grasp; a grasp of the wall at the open end needs a finger in the bore, which the single view never sees.
# The scene's roll is therefore a half-used one, as thin as a hand can hold: 6.2 cm across (paper wound on a
# 4.2 cm cardboard core, the brown discs at the ends), 22 cm long (a standard towel width), 80 g, the default
# paper-on-rubber friction. Upright on its end it tips over only beyond 16 deg (atan(3.1 / 11)).
ROLL_RADIUS = 0.031
ROLL_HALF_LENGTH = 0.11


def _paperroll(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    x, y = rng.uniform(-0.15, 0.1), rng.uniform(-0.08, 0.1)
    lying = rot_z(rng.uniform(-0.5, 0.5)) @ rot_y(np.pi / 2)
    roll = ObjectSpec(
        "roll",
        "manipulated",
        (
            _cyl(ROLL_RADIUS, ROLL_HALF_LENGTH, (0, 0, 0), (0.95, 0.95, 0.93, 1), "checker"),
            _cyl(0.021, ROLL_HALF_LENGTH + 0.0005, (0, 0, 0), (0.55, 0.42, 0.3, 1), "noise"),
        ),
        _v(x, y, ROLL_RADIUS),
        _q(lying),
        mass=0.08,
    )
    return [roll], GoalSpec("upright", None, axis=(0.0, 0.0, 1.0), tol_rot=0.3)


def _hanoi_ring(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    a, b = _sample_two(rng, _LEFT, _RIGHT, 0.22)
    c = (0.85, 0.2, 0.15, 1.0)
    parts = []
    n, R, r = 10, 0.034, 0.01
    for i in range(n):
        t = 2 * np.pi * (i + 0.5) / n
        half = R * np.tan(np.pi / n)
        qz = quat_mul(axis_angle_quat((0, 0, 1), t), axis_angle_quat((1, 0, 0), np.pi / 2))
        parts.append(
            PartSpec("capsule", (r, half), _v(R * np.cos(t), R * np.sin(t), 0), tuple(float(v) for v in qz), c, "noise")  # type: ignore[arg-type]
        )
    ring = ObjectSpec("ring", "manipulated", tuple(parts), _v(a[0], a[1], r), _yaw(rng.uniform(-0.8, 0.8)), mass=0.05)
    w = (0.72, 0.55, 0.36, 1.0)
    peg = ObjectSpec(
        "peg",
        "secondary",
        (_box(0.06, 0.06, 0.01, (0, 0, 0.01), w, "wood"), _cyl(0.012, 0.06, (0, 0, 0.08), w, "wood")),
        _v(b[0], b[1], 0.0),
        _yaw(rng.uniform(-0.6, 0.6)),
        mass=0.3,
    )
    return [ring, peg], _goal_place(_v(0.0, 0.0, 0.02 + r), tol_pos=0.02, tol_rot=0.4)


def _plug_charger(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    a, b = _sample_two(rng, ((-0.24, -0.1), (-0.12, 0.0)), ((0.0, 0.12), (0.06, 0.16)), 0.16)
    white = (0.93, 0.93, 0.9, 1.0)
    charger = ObjectSpec(
        "charger",
        "manipulated",
        (
            _box(0.022, 0.03, 0.02, (0, 0, 0.004), white, "checker"),
            _box(0.003, 0.0015, 0.008, (0.0, -0.01, -0.022), (0.75, 0.7, 0.45, 1), "flat"),
            _box(0.003, 0.0015, 0.008, (0.0, 0.01, -0.022), (0.75, 0.7, 0.45, 1), "flat"),
        ),
        _v(a[0], a[1], 0.03),
        _yaw(rng.uniform(-0.8, 0.8)),
        mass=0.05,
    )
    # the bar is 4 cm tall with a 3.6 x 3.6 cm pocket, 1.7 cm deep, at socket 2 (the goal): the charger's 1.4 cm
    # prongs go into it and its body rests on the bar's top (a solid bar left the prongs standing on its top)
    bw = (0.92, 0.92, 0.92, 1)
    ph, pd = 0.018, 0.017  # pocket half width, depth
    side = (0.2 - ph) / 2
    parts = [
        _box(side, 0.035, 0.02, (-(ph + side), 0, 0.02), bw, "fine"),
        _box(side, 0.035, 0.02, (ph + side, 0, 0.02), bw, "fine"),
        _box(ph, (0.035 - ph) / 2, 0.02, (0, (0.035 + ph) / 2, 0.02), bw, "fine"),
        _box(ph, (0.035 - ph) / 2, 0.02, (0, -(0.035 + ph) / 2, 0.02), bw, "fine"),
        _box(ph, ph, (0.04 - pd - 0.003) / 2, (0, 0, (0.04 - pd - 0.003) / 2), bw, "fine"),
    ]
    for i, sx in enumerate((-0.14, -0.07, 0.0, 0.07, 0.14)):
        z = 0.04 - pd - 0.0015 if sx == 0.0 else 0.0405  # socket 2's dark plate is the pocket's floor
        parts.append(_box(0.018, 0.018, 0.0015, (sx, 0, z), (0.2, 0.2, 0.22, 1), "noise", name=f"socket{i}"))
    parts.append(_box(0.012, 0.012, 0.004, (0.185, 0, 0.04), (0.85, 0.1, 0.1, 1), "flat", name="switch"))
    bar = ObjectSpec(
        "socket_bar", "secondary", tuple(parts), _v(b[0], b[1], 0.0), _yaw(rng.uniform(-0.3, 0.3)), mass=0.4
    )
    # the charger ends in socket 2 with its prongs inside the pocket, its body resting on the bar's top
    return [charger, bar], _goal_place(_v(0.0, 0.0, 0.04 + 0.016), tol_pos=0.012, tol_rot=0.25)


def _pour_cup(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    a, b = _sample_two(rng, _LEFT, ((0.05, 0.2), (0.0, 0.14)), 0.24)
    mc = (0.2, 0.45, 0.75, 1.0)
    mug = ObjectSpec(
        "mug",
        "manipulated",
        (
            _cyl(0.04, 0.048, (0, 0, 0), mc, "checker"),
            _box(0.006, 0.01, 0.03, (0.058, 0, 0), mc, "noise", name="handle"),
            _box(0.011, 0.01, 0.005, (0.046, 0, 0.025), mc, "noise"),
            _box(0.011, 0.01, 0.005, (0.046, 0, -0.025), mc, "noise"),
        ),
        _v(a[0], a[1], 0.048),
        _yaw(rng.uniform(-0.6, 0.6) - np.pi / 2),  # handle roughly towards the camera side
        mass=0.3,
    )
    g = (0.55, 0.56, 0.58, 1.0)
    parts = [_cyl(0.05, 0.004, (0, 0, 0.004), g, "noise"), *_ring_walls(0.075, 0.007, 0.025, 0.025, 14, g, "checker")]
    bowl = ObjectSpec(
        "bowl", "secondary", tuple(parts), _v(b[0], b[1], 0.0), _yaw(rng.uniform(-np.pi, np.pi)), mass=0.4
    )
    return [mug, bowl], GoalSpec("pour", None, axis=(0.0, 0.0, 1.0), angle=1.3, tol_pos=0.08)


def _carcass(name: str, hx: float, hy: float, hz: float, pos: Vec3, yaw: float, color) -> ObjectSpec:
    t = 0.01
    parts = (
        _box(hx, hy, t, (0, 0, 2 * hz - t), color, "wood"),
        _box(hx, hy, t, (0, 0, t), color, "wood"),
        _box(t, hy, hz, (-hx + t, 0, hz), color, "wood"),
        _box(t, hy, hz, (hx - t, 0, hz), color, "wood"),
        _box(hx, t, hz, (0, hy - t, hz), color, "wood"),
    )
    return ObjectSpec(name, "static", parts, pos, _yaw(yaw), free=False)


def _world_in(pos: Vec3, yaw: float, local: Vec3) -> Vec3:
    p = np.asarray(pos) + rot_z(yaw) @ np.asarray(local)
    return _v(*p)


def _drawer_open(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    cx, cy, yaw = rng.uniform(-0.1, 0.1), rng.uniform(0.16, 0.26), rng.uniform(-0.3, 0.3)
    hx, hy, hz = 0.2, 0.16, 0.1
    body_c = (0.85, 0.84, 0.8, 1.0)
    carcass = _carcass("cabinet", hx, hy, hz, _v(cx, cy, 0.0), yaw, body_c)
    front = (0.55, 0.38, 0.25, 1.0)
    metal = (0.25, 0.25, 0.27, 1.0)
    # drawer body frame: centre of the front panel, the panel flush with the carcass front and inset in
    # its opening (inner faces at +-(hx - 2t) and [2t, 2hz - 2t] with t = 1 cm walls) with a 3 mm gap all
    # round: a front wider than the opening would interpenetrate the carcass and jam the slide
    gap = 0.003
    parts = (
        _box(hx - 0.02 - gap, 0.01, hz - 0.02 - gap, (0, 0, 0), front, "wood", name="front"),
        _box(0.07, 0.008, 0.008, (0, -0.04, 0), metal, "noise", name="handle"),
        _box(0.006, 0.016, 0.008, (-0.06, -0.02, 0), metal, "flat"),
        _box(0.006, 0.016, 0.008, (0.06, -0.02, 0), metal, "flat"),
        _box(hx - 0.025, hy - 0.03, 0.005, (0, hy - 0.02, -hz + 0.03), front, "noise"),
        _box(0.005, hy - 0.03, 0.04, (-hx + 0.03, hy - 0.02, -hz + 0.07), front, "noise"),
        _box(0.005, hy - 0.03, 0.04, (hx - 0.03, hy - 0.02, -hz + 0.07), front, "noise"),
    )
    drawer = ObjectSpec(
        "drawer",
        "manipulated",
        parts,
        _world_in(_v(cx, cy, 0.0), yaw, _v(0, -hy - 0.0, hz)),
        _yaw(yaw),
        mass=1.0,
        free=False,
        articulation=ArticulationSpec("slide", (0.0, -1.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.26), 0.0),
    )
    return [carcass, drawer], GoalSpec("slide_open", None, value=0.15, tol_pos=0.03)


def _cabinet_open(rng: np.random.Generator) -> tuple[list[ObjectSpec], GoalSpec]:
    cx, cy, yaw = rng.uniform(-0.12, 0.08), rng.uniform(0.16, 0.26), rng.uniform(-0.3, 0.3)
    hx, hy, hz = 0.16, 0.14, 0.17
    carcass = _carcass("cabinet", hx, hy, hz, _v(cx, cy, 0.0), yaw, (0.8, 0.8, 0.76, 1.0))
    door_c = (0.42, 0.55, 0.45, 1.0)
    metal = (0.25, 0.25, 0.27, 1.0)
    w = hx - 0.004
    parts = (
        _box(w, 0.01, hz - 0.004, (0, 0, 0), door_c, "wood", name="front"),
        _box(0.008, 0.008, 0.06, (w - 0.04, -0.04, 0), metal, "noise", name="handle"),
        _box(0.008, 0.016, 0.006, (w - 0.04, -0.02, 0.05), metal, "flat"),
        _box(0.008, 0.016, 0.006, (w - 0.04, -0.02, -0.05), metal, "flat"),
    )
    door = ObjectSpec(
        "door",
        "manipulated",
        parts,
        _world_in(_v(cx, cy, 0.0), yaw, _v(0, -hy - 0.01, hz)),
        _yaw(yaw),
        mass=0.8,
        free=False,
        # hinge on the door's left edge; positive values swing the right edge towards the camera
        articulation=ArticulationSpec("hinge", (0.0, 0.0, -1.0), (-w, 0.0, 0.0), (0.0, 1.9), 0.0),
    )
    return [carcass, door], GoalSpec("hinge_open", None, value=1.0, tol_rot=0.2)


_BUILDERS: dict[str, Callable[[np.random.Generator], tuple[list[ObjectSpec], GoalSpec]]] = {
    "coke_tray": _coke_tray,
    "sponge_tray": _sponge_tray,
    "tennisball": _tennisball,
    "cleanup_box": _cleanup_box,
    "paperroll": _paperroll,
    "hanoi_ring": _hanoi_ring,
    "plug_charger": _plug_charger,
    "pour_cup": _pour_cup,
    "drawer_open": _drawer_open,
    "cabinet_open": _cabinet_open,
}

_CAMERAS: dict[str, CameraSpec] = {
    "drawer_open": CameraSpec(pos=(0.28, -0.62, 0.5), lookat=(0.0, 0.1, 0.08)),
    "cabinet_open": CameraSpec(pos=(0.3, -0.66, 0.55), lookat=(0.0, 0.08, 0.14)),
}


def sample_scene(task: str, seed: int = 0) -> SceneSpec:
    """The scene of ``task`` with initial poses drawn from ``seed`` (deterministic).

    Raises:
        InvalidConfig: unknown task (the message lists the valid names).
    """
    check_task(task)
    rng = np.random.default_rng([TASKS.index(task), int(seed) & 0xFFFFFFFF])
    objects, goal = _BUILDERS[task](rng)
    return SceneSpec(
        task=task,
        seed=int(seed),
        objects=(*_static_room(), *objects),
        goal=goal,
        camera=_CAMERAS.get(task, CameraSpec()),
        description=TASK_DESCRIPTIONS[task],
    )
