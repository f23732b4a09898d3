"""Solid value-noise textures of the table and label atlases of the objects (deterministic per seed)."""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np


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
