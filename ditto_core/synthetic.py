"""A small procedural RGB-D sequence generator with known rigid motion (for tests and benchmarks).

A textured box or cylinder (the manipulated object) and optionally a second shape (the secondary object,
e.g. a container) stand on a textured table plane, seen by a pinhole camera with OpenCV axes. Between
``t_start`` and ``t_stop`` the object moves rigidly (lifted, shifted, tilted with a smooth profile),
optionally held by an occluding skin-coloured "hand" ellipsoid that appears shortly before ``t_start``.
Depth gets Gaussian noise whose standard deviation grows with z^2 (like a stereo/ToF sensor) and random
dropouts (NaN). Colours come from a solid 3D value-noise texture fixed to each body, so the appearance moves
rigidly with the body (no UV mapping needed) and shading is mild Lambertian.

Frames are rendered lazily on first access (about 0.1-0.3 s per 640x480 frame), so extracting 11 sampled
frames of a 40-frame recording renders only those. Everything is deterministic given the seed.

Frames: world z up, the table is z = 0; ``T_cam_world`` maps world to camera (OpenCV axes); body frames
have their origin at the shape's centre.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import cv2
import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.mixing import so3_exp
from ditto_core.recording import MaskKind, Recording, TimeSteps

__all__ = [
    "Shape",
    "SyntheticConfig",
    "SyntheticSequence",
    "LiveScene",
    "make_sequence",
    "make_live_scene",
    "look_at",
    "pose",
    "main",
]

ShapeKind = Literal["box", "cylinder"]
_ID_TABLE, _ID_OBJECT, _ID_SECONDARY, _ID_HAND = 1, 2, 3, 4


@dataclass(frozen=True)
class Shape:
    """A textured body. ``size``: box full extents (x, y, z) metres; cylinder (diameter, diameter, height)."""

    kind: ShapeKind = "box"
    size: tuple[float, float, float] = (0.07, 0.05, 0.11)
    texture_seed: int = 1
    # base colour (RGB 0..1) the texture modulates
    tint: tuple[float, float, float] = (0.8, 0.5, 0.3)


@dataclass(frozen=True)
class SyntheticConfig:
    """Scene, motion and sensor parameters of :func:`make_sequence`."""

    width: int = 640
    height: int = 480
    fx: float = 600.0
    fy: float = 600.0
    num_frames: int = 40
    t_start: int = 8  # the hand holds the object from here ...
    t_stop: int = 32  # ... until here; the object moves in between
    # the manipulated object: a label-textured box (a cylinder, e.g. a can, works too)
    object: Shape = Shape("box", (0.08, 0.06, 0.12), texture_seed=1, tint=(0.8, 0.3, 0.25))
    # object centre on the table (x, y) in metres and yaw in radians at frame 0
    object_xy: tuple[float, float] = (-0.06, 0.0)
    object_yaw: float = 0.3
    secondary: Shape | None = Shape("cylinder", (0.12, 0.12, 0.06), texture_seed=7, tint=(0.3, 0.5, 0.8))
    secondary_xy: tuple[float, float] = (0.12, 0.05)
    # total object motion between t_start and t_stop: world translation (m) and rotation vector (rad, about its centre)
    motion_translation: tuple[float, float, float] = (0.10, 0.03, 0.09)
    motion_rotation: tuple[float, float, float] = (0.0, 0.35, 0.25)
    hand: bool = True
    # depth noise sigma = depth_noise * z^2 (metres; 0.0015 -> 0.7 mm at 0.7 m); fraction of depth dropouts
    depth_noise: float = 0.0015
    dropout: float = 0.01
    rgb_noise: float = 2.0  # sensor noise, grey levels
    camera_eye: tuple[float, float, float] = (0.0, -0.33, 0.36)
    camera_target: tuple[float, float, float] = (0.02, 0.02, 0.05)
    seed: int = 0


@dataclass(frozen=True)
class SyntheticSequence:
    """A rendered demonstration with ground truth.

    Attributes:
        recording: the lazily rendered :class:`Recording` with exact object/secondary/hand masks and time steps.
        T_cam_body: (N, 4, 4) true object body poses in the camera frame, per frame.
        T_cam_secondary: (4, 4) true secondary body pose in the camera frame, or None.
        T_cam_world: (4, 4) world -> camera.
        config: the generating configuration.
    """

    recording: Recording
    T_cam_body: np.ndarray
    T_cam_secondary: np.ndarray | None
    T_cam_world: np.ndarray
    config: SyntheticConfig


@dataclass(frozen=True)
class LiveScene:
    """One rendered live frame with the objects moved, plus the true demo->live transforms (camera frame)."""

    recording: Recording
    T_live_demo_object: np.ndarray
    T_live_demo_secondary: np.ndarray | None
    T_cam_body: np.ndarray
    T_cam_secondary: np.ndarray | None


def pose(R: np.ndarray | None = None, t: np.ndarray | tuple[float, ...] | None = None) -> np.ndarray:
    """(4, 4) transform from a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """``T_cam_world`` of a camera at ``eye`` looking at ``target`` (OpenCV axes: x right, y down, z forward)."""
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T_world_cam = pose(np.stack([x, y, z], axis=1), eye)
    return np.linalg.inv(T_world_cam)


# --- texture ---------------------------------------------------------------------------------------------


def _hash_noise(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((1 << 16, 3)).astype(np.float32)


def _value_noise(q: np.ndarray, table: np.ndarray, cell: float) -> np.ndarray:
    """(M, 3) trilinear value noise in [0, 1] at (M, 3) points q (metres) on a lattice of ``cell`` metres."""
    g = q / cell
    i0 = np.floor(g).astype(np.int64)
    f = (g - i0).astype(np.float32)
    f = f * f * (3 - 2 * f)  # smoothstep: continuous derivatives for flow
    out = np.zeros((q.shape[0], 3), np.float32)
    for dx in (0, 1):
        wx = f[:, 0] if dx else 1 - f[:, 0]
        for dy in (0, 1):
            wy = f[:, 1] if dy else 1 - f[:, 1]
            for dz in (0, 1):
                wz = f[:, 2] if dz else 1 - f[:, 2]
                h = ((i0[:, 0] + dx) * 73856093) ^ ((i0[:, 1] + dy) * 19349663) ^ ((i0[:, 2] + dz) * 83492791)
                out += (wx * wy * wz)[:, None] * table[h & 0xFFFF]
    return out


def _texture(q: np.ndarray, seed: int, tint: tuple[float, float, float], cells: tuple[float, ...]) -> np.ndarray:
    """(M, 3) float RGB in [0, 1]: multi-octave value noise, thresholded into blobs for strong corners."""
    table = _tables(seed)
    acc = np.zeros((q.shape[0], 3), np.float32)
    wsum = 0.0
    for k, c in enumerate(cells):
        w = 0.6**k
        acc += w * _value_noise(q + 0.123 * (k + 1), table, c)
        wsum += w
    acc /= wsum
    lum = acc.mean(axis=1, keepdims=True)
    blobs = 1.0 / (1.0 + np.exp(-(lum - 0.5) * 18.0))  # contrast stretch: dark/bright spots with sharp edges
    col = np.asarray(tint, np.float32) * (0.35 + 0.65 * blobs) + 0.25 * (acc - 0.5)
    return np.clip(col, 0.0, 1.0)


@lru_cache(maxsize=16)
def _tables(seed: int) -> np.ndarray:
    return _hash_noise(seed)


_TABLE_EXTENT = 0.8  # the table texture covers [-0.8, 0.8]^2 metres at 1 mm per texel
_TABLE_TEXEL = 0.001


@lru_cache(maxsize=4)
def _table_image(seed: int, tint: tuple[float, float, float]) -> np.ndarray:
    """(N, N, 3) float32 table texture: multi-scale smooth noise with contrast stretch (2D, remapped fast)."""
    n = int(round(2 * _TABLE_EXTENT / _TABLE_TEXEL))
    rng = np.random.default_rng(seed)
    acc = np.zeros((n, n, 3), np.float32)
    wsum = 0.0
    for k, cells in enumerate((40, 120, 320)):
        w = 0.6**k
        small = rng.random((cells, cells, 3)).astype(np.float32)
        acc += w * cv2.resize(small, (n, n), interpolation=cv2.INTER_CUBIC)
        wsum += w
    acc /= wsum
    lum = acc.mean(axis=2, keepdims=True)
    blobs = 1.0 / (1.0 + np.exp(-(lum - 0.5) * 10.0))
    return np.clip(np.asarray(tint, np.float32) * (0.4 + 0.6 * blobs) + 0.25 * (acc - 0.5), 0.0, 1.0)


_LABEL_TEXEL = 0.0005  # object label textures: 0.5 mm per texel (about 2 texels per pixel at 0.6 m)


def _atlas_size(kind: str, size: np.ndarray) -> tuple[float, float]:
    """(width, height) in metres of a shape's texture atlas (see :func:`_atlas_uv`)."""
    if kind == "box":
        t = float(np.max(size)) + 0.01
        return 3 * t, 2 * t
    r, h = float(size[0]) / 2, float(size[2])
    return max(2 * np.pi * r, 4 * r) + 0.01, h + 2 * r + 0.02


def _atlas_uv(kind: str, size: np.ndarray, q: np.ndarray, n_body: np.ndarray) -> np.ndarray:
    """(M, 2) atlas coordinates in metres of body-frame surface points q with body-frame normals n_body.

    Box: one tile per face (column = normal axis, row = normal sign). Cylinder: the side unrolled by arc
    length, both caps below it.
    """
    uv = np.zeros((q.shape[0], 2))
    if kind == "box":
        t = float(np.max(size)) + 0.01
        axis = np.argmax(np.abs(n_body), axis=1)
        sign = (n_body[np.arange(q.shape[0]), axis] > 0).astype(np.float64)
        others = np.array([[1, 2], [0, 2], [0, 1]])[axis]
        qi = q[np.arange(q.shape[0]), others[:, 0]]
        qj = q[np.arange(q.shape[0]), others[:, 1]]
        uv[:, 0] = axis * t + qi + t / 2
        uv[:, 1] = sign * t + qj + t / 2
        return uv
    r, h = float(size[0]) / 2, float(size[2])
    side = np.abs(n_body[:, 2]) < 0.5
    uv[side, 0] = (np.arctan2(q[side, 1], q[side, 0]) + np.pi) * r
    uv[side, 1] = q[side, 2] + h / 2
    cap = ~side
    top = (n_body[:, 2] > 0).astype(np.float64)
    uv[cap, 0] = q[cap, 0] + r + top[cap] * (2 * r + 0.005)
    uv[cap, 1] = h + 0.01 + q[cap, 1] + r
    return uv


@lru_cache(maxsize=16)
def _label_image(seed: int, tint: tuple[float, float, float], w_m: float, h_m: float) -> np.ndarray:
    """(H, W, 3) float32 "product label" texture: soft noise plus sharp random rectangles, discs, lines and
    letters in contrasting colours (corners and edges for keypoint matchers, texture for flow)."""
    rng = np.random.default_rng(seed)
    w, h = int(np.ceil(w_m / _LABEL_TEXEL)), int(np.ceil(h_m / _LABEL_TEXEL))
    base = cv2.resize(rng.random((max(2, h // 40), max(2, w // 40), 3)).astype(np.float32), (w, h))
    img = (np.asarray(tint, np.float32) * (0.6 + 0.4 * base) * 255).astype(np.uint8)
    mm = 1.0 / (_LABEL_TEXEL * 1000)  # texels per millimetre
    n = int(w_m * h_m / (0.008**2))
    letters = "ABCDEFGHKMNPRSTUVWXYZ0123456789"
    for _ in range(n):
        col = tuple(int(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        s = float(rng.uniform(2, 14)) * mm
        kind = rng.integers(0, 4)
        if kind == 0:
            cv2.rectangle(img, (x, y), (int(x + s * rng.uniform(0.5, 2)), int(y + s * rng.uniform(0.5, 2))), col, -1)
        elif kind == 1:
            cv2.circle(img, (x, y), max(1, int(s / 2)), col, -1, lineType=cv2.LINE_AA)
        elif kind == 2:
            ang = rng.uniform(0, np.pi)
            p2 = (int(x + 2 * s * np.cos(ang)), int(y + 2 * s * np.sin(ang)))
            cv2.line(img, (x, y), p2, col, max(1, int(0.1 * s)), lineType=cv2.LINE_AA)
        else:
            text = "".join(rng.choice(list(letters), size=int(rng.integers(1, 4))))
            cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, s / 22.0, col, max(1, int(s / 10)), cv2.LINE_AA)
    soft = cv2.GaussianBlur(img, (0, 0), 0.6)
    return soft.astype(np.float32) / 255.0


def _sample(tex: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Bilinear lookup of (M,) texel coordinates in an (H, W, 3) float32 image, reflecting at the border."""
    m = px.shape[0]
    rows = -(-m // 1024)  # remap wants maps with < 32767 rows: lay the points out 1024 per row
    mx = np.zeros(rows * 1024, np.float32)
    my = np.zeros(rows * 1024, np.float32)
    mx[:m], my[:m] = px, py
    out = cv2.remap(
        tex, mx.reshape(rows, 1024), my.reshape(rows, 1024), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT
    )
    return out.reshape(-1, 3)[:m]


# --- ray casting -----------------------------------------------------------------------------------------


def _hit_box(o: np.ndarray, d: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameters (M,) (inf = miss) and body-frame normals (M, 3) of rays o + t d against a box."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    tlo = np.minimum(t1, t2)
    thi = np.maximum(t1, t2)
    tmin = np.nanmax(tlo, axis=1)
    tmax = np.nanmin(thi, axis=1)
    hit = (tmax >= tmin) & (tmin > 1e-6)
    t = np.where(hit, tmin, np.inf)
    axis = np.nanargmax(tlo, axis=1)
    n = np.zeros_like(o)
    n[np.arange(o.shape[0]), axis] = -np.sign(d[np.arange(o.shape[0]), axis])
    return t, n


def _hit_cylinder(o: np.ndarray, d: np.ndarray, r: float, hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameters and normals against a closed cylinder of radius r, axis z, half-height hz."""
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    b = 2 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1])
    c = o[:, 0] ** 2 + o[:, 1] ** 2 - r * r
    disc = b * b - 4 * a * c
    t = np.full(o.shape[0], np.inf)
    n = np.zeros_like(o)
    ok = (disc >= 0) & (a > 1e-12)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = (-b - sq) / (2 * a)
    z = o[:, 2] + ts * d[:, 2]
    side = ok & (ts > 1e-6) & (np.abs(z) <= hz)
    t[side] = ts[side]
    p = o + ts[:, None] * d
    n[side, 0], n[side, 1] = p[side, 0] / r, p[side, 1] / r
    for sgn in (1.0, -1.0):
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = (sgn * hz - o[:, 2]) / d[:, 2]
        pc = o + tc[:, None] * d
        cap = (tc > 1e-6) & (pc[:, 0] ** 2 + pc[:, 1] ** 2 <= r * r) & (tc < t)
        t[cap] = tc[cap]
        n[cap] = [0.0, 0.0, sgn]
    return t, n


def _hit_ellipsoid(o: np.ndarray, d: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    os_, ds = o / radii, d / radii
    a = np.sum(ds * ds, axis=1)
    b = 2 * np.sum(os_ * ds, axis=1)
    c = np.sum(os_ * os_, axis=1) - 1.0
    disc = b * b - 4 * a * c
    ok = disc >= 0
    ts = (-b - np.sqrt(np.where(ok, disc, 0.0))) / (2 * a)
    hit = ok & (ts > 1e-6)
    t = np.where(hit, ts, np.inf)
    p = o + ts[:, None] * d
    n = p / (radii**2)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return t, n


@dataclass(frozen=True)
class _Body:
    ident: int
    T_world_body: np.ndarray
    kind: Literal["box", "cylinder", "ellipsoid", "plane"]
    size: np.ndarray = field(default_factory=lambda: np.zeros(3))
    texture_seed: int = 0
    tint: tuple[float, float, float] = (0.5, 0.5, 0.5)
    cells: tuple[float, ...] = (0.012, 0.005, 0.0025)


def _rows(p: np.ndarray, M: np.ndarray) -> np.ndarray:
    """(N, 3) @ (3, 3) via einsum: OpenBLAS threading makes this shape ~10x slower with ``@`` here."""
    return np.einsum("ni,ij->nj", p, M)


def _candidates(b: _Body, K: Intrinsics, T_cam_world: np.ndarray) -> np.ndarray | None:
    """Flat pixel indices inside the projected bounding sphere of a finite body (None = all pixels)."""
    if b.kind == "plane":
        return None
    radius = float(np.linalg.norm(b.size if b.kind == "ellipsoid" else b.size / 2))
    c = T_cam_world[:3, :3] @ b.T_world_body[:3, 3] + T_cam_world[:3, 3]
    if c[2] - radius <= 1e-3:
        return None  # too close to (or behind) the camera for a simple bound
    u, v = K.fx * c[0] / c[2] + K.cx, K.fy * c[1] / c[2] + K.cy
    ru = K.fx * radius / (c[2] - radius) + 2
    rv = K.fy * radius / (c[2] - radius) + 2
    u0, u1 = max(0, int(u - ru)), min(K.width, int(u + ru) + 1)
    v0, v1 = max(0, int(v - rv)), min(K.height, int(v + rv) + 1)
    if u0 >= u1 or v0 >= v1:
        return np.zeros(0, np.int64)
    vv, uu = np.mgrid[v0:v1, u0:u1]
    return (vv * K.width + uu).reshape(-1)


def _render(
    bodies: list[_Body], K: Intrinsics, T_cam_world: np.ndarray, rng: np.random.Generator, cfg: SyntheticConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RGB (H, W, 3) uint8, depth (H, W) float32 metres (noisy, NaN dropouts), ids (H, W) int."""
    h, w = K.height, K.width
    v, u = np.mgrid[0:h, 0:w]
    dc = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, dtype=np.float64)], axis=-1).reshape(-1, 3)
    T_world_cam = np.linalg.inv(T_cam_world)
    dw = _rows(dc, T_world_cam[:3, :3].T)
    ow = T_world_cam[:3, 3]
    best = np.full(dc.shape[0], np.inf)  # ray parameter == camera depth since dc has z = 1
    ids = np.zeros(dc.shape[0], np.int32)
    normals = np.zeros_like(dc)
    for b in bodies:
        R = b.T_world_body[:3, :3]
        cand = _candidates(b, K, T_cam_world)  # pixels whose rays may hit b (projected bounding sphere)
        if cand is not None and cand.size == 0:
            continue
        db = _rows(dw, R) if cand is None else _rows(dw[cand], R)
        obm = np.broadcast_to((ow - b.T_world_body[:3, 3]) @ R, db.shape)
        if b.kind == "plane":
            with np.errstate(divide="ignore", invalid="ignore"):
                t = -obm[:, 2] / db[:, 2]
            t = np.where(t > 1e-6, t, np.inf)
            n = np.broadcast_to(np.array([0.0, 0.0, 1.0]), db.shape)
        elif b.kind == "box":
            t, n = _hit_box(obm, db, b.size / 2)
        elif b.kind == "cylinder":
            t, n = _hit_cylinder(obm, db, float(b.size[0]) / 2, float(b.size[2]) / 2)
        else:
            t, n = _hit_ellipsoid(obm, db, b.size)
        pix = np.arange(dc.shape[0]) if cand is None else cand
        closer = t < best[pix]
        best[pix[closer]] = t[closer]
        ids[pix[closer]] = b.ident
        normals[pix[closer]] = _rows(n[closer], R.T)  # world-frame normals
    rgb = np.zeros((dc.shape[0], 3), np.float32)
    light = np.array([0.3, -0.5, 0.8])
    light /= np.linalg.norm(light)
    for b in bodies:
        sel = np.flatnonzero(ids == b.ident)
        if sel.size == 0:
            continue
        pw = ow + best[sel, None] * dw[sel]
        qb = _rows(pw - b.T_world_body[:3, 3], b.T_world_body[:3, :3])
        if b.kind == "plane":
            tex = _table_image(b.texture_seed, b.tint)
            col = _sample(tex, (qb[:, 0] + _TABLE_EXTENT) / _TABLE_TEXEL, (qb[:, 1] + _TABLE_EXTENT) / _TABLE_TEXEL)
        elif b.kind in ("box", "cylinder"):
            tex = _label_image(b.texture_seed, b.tint, *_atlas_size(b.kind, b.size))
            uv = _atlas_uv(b.kind, b.size, qb, _rows(normals[sel], b.T_world_body[:3, :3]))
            col = _sample(tex, uv[:, 0] / _LABEL_TEXEL, uv[:, 1] / _LABEL_TEXEL)
        else:
            col = _texture(qb, b.texture_seed, b.tint, b.cells)
        shade = 0.75 + 0.25 * np.clip(np.einsum("ni,i->n", normals[sel], light), 0.0, 1.0)
        rgb[sel] = col * shade[:, None]
    img = rgb.reshape(h, w, 3) * 255.0
    if cfg.rgb_noise > 0:
        img = img + rng.normal(0.0, cfg.rgb_noise, img.shape)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    z = best.reshape(h, w)
    depth = z + rng.normal(0.0, 1.0, z.shape) * cfg.depth_noise * z * z
    depth[~np.isfinite(z)] = np.nan
    if cfg.dropout > 0:
        depth[rng.random(z.shape) < cfg.dropout] = np.nan
    return img, depth.astype(np.float32), ids.reshape(h, w)


# --- scenes ----------------------------------------------------------------------------------------------


def _resting_pose(shape: Shape, xy: tuple[float, float], yaw: float) -> np.ndarray:
    return pose(so3_exp(np.array([0.0, 0.0, yaw])), (xy[0], xy[1], shape.size[2] / 2))


def _smooth(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3 - 2 * s)


def _object_pose(cfg: SyntheticConfig, i: int) -> np.ndarray:
    P0 = _resting_pose(cfg.object, cfg.object_xy, cfg.object_yaw)
    s = _smooth((i - cfg.t_start) / max(1, cfg.t_stop - cfg.t_start))
    R = so3_exp(s * np.asarray(cfg.motion_rotation)) @ P0[:3, :3]  # rotation about the body centre (world axes)
    return pose(R, P0[:3, 3] + s * np.asarray(cfg.motion_translation))


def _hand_pose(cfg: SyntheticConfig, i: int, T_world_body: np.ndarray) -> np.ndarray | None:
    """The hand covers part of the object's camera-facing side; it approaches two frames before t_start."""
    if not cfg.hand or i < cfg.t_start - 2 or i > cfg.t_stop + 2:
        return None
    half = np.asarray(cfg.object.size) / 2
    T_body_world = np.linalg.inv(T_world_body)
    cam_w = (
        -look_at(np.asarray(cfg.camera_eye), np.asarray(cfg.camera_target))[:3, :3].T
        @ look_at(np.asarray(cfg.camera_eye), np.asarray(cfg.camera_target))[:3, 3]
    )
    to_cam = T_body_world[:3, :3] @ (cam_w - T_world_body[:3, 3])  # camera direction in the body frame
    to_cam[2] = 0.0
    to_cam /= max(np.linalg.norm(to_cam), 1e-9)
    side = np.array([-to_cam[1], to_cam[0], 0.0])
    # palm on the camera-facing side, shifted sideways so that about a third of the object stays hidden
    offset = to_cam * (max(half[0], half[1]) + 0.012) + side * (0.6 * half[0]) + np.array([0.0, 0.0, 0.01])
    if i < cfg.t_start:  # approaching
        offset = offset + side * 0.03 * (cfg.t_start - i) + np.array([0.0, 0.0, 0.02])
    elif i > cfg.t_stop:  # leaving
        offset = offset + side * 0.03 * (i - cfg.t_stop) + np.array([0.0, 0.0, 0.02])
    R = np.stack([side, to_cam, np.array([0.0, 0.0, 1.0])], axis=1)  # palm thin along to_cam
    return T_world_body @ pose(R, offset)


def _bodies(
    cfg: SyntheticConfig, T_obj: np.ndarray, T_sec: np.ndarray | None, T_hand: np.ndarray | None
) -> list[_Body]:
    bodies = [
        _Body(
            _ID_TABLE,
            np.eye(4),
            "plane",
            texture_seed=cfg.seed + 101,
            tint=(0.75, 0.65, 0.5),
            cells=(0.03, 0.01, 0.004),
        ),
        _Body(
            _ID_OBJECT, T_obj, cfg.object.kind, np.asarray(cfg.object.size), cfg.object.texture_seed, cfg.object.tint
        ),
    ]
    if cfg.secondary is not None and T_sec is not None:
        s = cfg.secondary
        bodies.append(_Body(_ID_SECONDARY, T_sec, s.kind, np.asarray(s.size), s.texture_seed, s.tint))
    if T_hand is not None:
        bodies.append(
            _Body(_ID_HAND, T_hand, "ellipsoid", np.array([0.04, 0.018, 0.045]), 55, (0.85, 0.62, 0.5), (0.02, 0.008))
        )
    return bodies


def _intrinsics(cfg: SyntheticConfig) -> Intrinsics:
    return Intrinsics(cfg.fx, cfg.fy, (cfg.width - 1) / 2, (cfg.height - 1) / 2, cfg.width, cfg.height)


def _lazy_recording(
    render: Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray]],
    n: int,
    K: Intrinsics,
    ts: TimeSteps,
    source: str,
) -> Recording:
    cached = lru_cache(maxsize=64)(render)
    ids_of = {MaskKind.OBJECT: _ID_OBJECT, MaskKind.SECONDARY: _ID_SECONDARY, MaskKind.HAND: _ID_HAND}

    def mask(kind: MaskKind, i: int) -> np.ndarray | None:
        m = cached(i)[2] == ids_of[MaskKind(kind)]
        return m if m.any() else None

    return Recording(
        intrinsics=K,
        num_frames=n,
        time_steps=ts,
        load_rgb=lambda i: cached(i)[0].copy(),
        load_depth=lambda i: cached(i)[1].copy(),
        load_mask=mask,
        source=source,
        layout="arrays",
    )


def make_sequence(config: SyntheticConfig | None = None) -> SyntheticSequence:
    """A lazily rendered demonstration: object moved between ``t_start`` and ``t_stop`` (frame 0 hand-free)."""
    cfg = config or SyntheticConfig()
    K = _intrinsics(cfg)
    T_cam_world = look_at(np.asarray(cfg.camera_eye), np.asarray(cfg.camera_target))
    T_sec = _resting_pose(cfg.secondary, cfg.secondary_xy, 0.0) if cfg.secondary is not None else None
    T_obj = np.stack([_object_pose(cfg, i) for i in range(cfg.num_frames)])

    def render(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng([cfg.seed, i])
        return _render(_bodies(cfg, T_obj[i], T_sec, _hand_pose(cfg, i, T_obj[i])), K, T_cam_world, rng, cfg)

    rec = _lazy_recording(render, cfg.num_frames, K, TimeSteps(cfg.t_start, cfg.t_stop), f"<synthetic seed={cfg.seed}>")
    return SyntheticSequence(
        recording=rec,
        T_cam_body=np.einsum("ij,njk->nik", T_cam_world, T_obj),
        T_cam_secondary=None if T_sec is None else T_cam_world @ T_sec,
        T_cam_world=T_cam_world,
        config=cfg,
    )


def make_live_scene(
    sequence: SyntheticSequence,
    *,
    object_shift: tuple[float, float] = (0.05, -0.04),
    object_yaw: float = 0.5,
    secondary_shift: tuple[float, float] = (-0.02, 0.04),
    secondary_yaw: float = 0.0,
    seed: int = 1,
) -> LiveScene:
    """One live frame: the objects of ``sequence`` at new table poses (shift in metres, yaw in radians, about
    their own vertical axes), seen by the same camera, no hand; with the true demo->live transforms."""
    cfg = sequence.config
    K = _intrinsics(cfg)
    T_cw = sequence.T_cam_world
    P0 = _object_pose(cfg, 0)
    T_obj = pose(so3_exp(np.array([0.0, 0.0, object_yaw])) @ P0[:3, :3], P0[:3, 3] + np.array([*object_shift, 0.0]))
    T_sec = None
    if cfg.secondary is not None:
        S0 = _resting_pose(cfg.secondary, cfg.secondary_xy, 0.0)
        T_sec = pose(
            so3_exp(np.array([0.0, 0.0, secondary_yaw])) @ S0[:3, :3], S0[:3, 3] + np.array([*secondary_shift, 0.0])
        )

    def render(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng([cfg.seed, 1000 + seed])
        return _render(_bodies(cfg, T_obj, T_sec, None), K, T_cw, rng, cfg)

    rec = _lazy_recording(render, 1, K, TimeSteps(), f"<synthetic live seed={seed}>")
    T_live_demo_object = (T_cw @ T_obj) @ np.linalg.inv(T_cw @ P0)
    T_live_demo_secondary = None
    if T_sec is not None and sequence.T_cam_secondary is not None:
        T_live_demo_secondary = (T_cw @ T_sec) @ np.linalg.inv(sequence.T_cam_secondary)
    return LiveScene(
        recording=rec,
        T_live_demo_object=T_live_demo_object,
        T_live_demo_secondary=T_live_demo_secondary,
        T_cam_body=T_cw @ T_obj,
        T_cam_secondary=None if T_sec is None else T_cw @ T_sec,
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m ditto_core.synthetic OUT_DIR``: write a demo episode (``OUT_DIR/demo``) and a live view
    (``OUT_DIR/live``) in the DITTO layout with our ``masks/``, plus the ground truth as ``OUT_DIR/truth.npz``."""
    import argparse

    from ditto_core.io import save_episode

    ap = argparse.ArgumentParser(prog="python -m ditto_core.synthetic", description=main.__doc__)
    ap.add_argument("out_dir")
    ap.add_argument("--resolution", default="640x480")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    w, h = (int(x) for x in args.resolution.split("x"))
    cfg = SyntheticConfig(width=w, height=h, fx=600.0 * w / 640, fy=600.0 * w / 640, seed=args.seed)
    seq = make_sequence(cfg)
    live = make_live_scene(
        seq, object_shift=(0.06, -0.08), object_yaw=0.35, secondary_shift=(-0.06, 0.08), secondary_yaw=0.7
    )
    from pathlib import Path

    out = Path(args.out_dir)
    save_episode(out / "demo", seq.recording)
    save_episode(out / "live", live.recording)
    np.savez(
        out / "truth.npz",
        T_cam_body=seq.T_cam_body,
        T_live_demo_object=live.T_live_demo_object,
        T_live_demo_secondary=live.T_live_demo_secondary if live.T_live_demo_secondary is not None else np.eye(4),
    )
    print(f"wrote {out / 'demo'} ({cfg.num_frames} frames), {out / 'live'} and {out / 'truth.npz'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
