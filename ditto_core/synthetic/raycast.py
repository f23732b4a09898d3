"""Ray casting of boxes, cylinders, ellipsoids and the table plane into RGB, depth and body ids."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.synthetic.config import SyntheticConfig
from ditto_core.synthetic.texture import (
    _LABEL_TEXEL,
    _TABLE_EXTENT,
    _TABLE_TEXEL,
    _atlas_size,
    _atlas_uv,
    _label_image,
    _sample,
    _table_image,
    _texture,
)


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
