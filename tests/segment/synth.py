"""A tiny ray-cast tabletop demonstration with ground truth (boxes: table, object, tray, hand, sleeve).

Independent of the benchmark's MuJoCo scenes so the segmentation tests stay fast and self-contained:
a textured object is approached by a skin-coloured hand with a sleeve that enters from the image
border, lifted, carried onto a tray and released; masks, poses and grasp/release frames are known.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.recording import MaskKind, Recording, TimeSteps


@dataclass
class Box:
    half: np.ndarray  # (3,) half sizes, metres
    T_w_b: np.ndarray  # (4, 4) world <- box
    color: np.ndarray  # (3,) 0..255
    texture: float  # 0 = flat colour, else block-texture cell size in metres
    label: int


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """T_w_c for an OpenCV camera at ``eye`` looking at ``target`` (world z up)."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.array([0, 0, 1.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return _pose(np.stack([x, y, z], axis=1), eye)


def _hash(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    h = (ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791) ^ (seed * 2654435761)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFF).astype(np.float64) / 65535.0


def render(boxes: list[Box], K: Intrinsics, T_w_c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast boxes: rgb (H, W, 3) uint8, depth (H, W) float32 metres (inf = miss), label (H, W) int."""
    h, w = K.height, K.width
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    d_c = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1).reshape(-1, 3)
    best = np.full(d_c.shape[0], np.inf)
    label = np.zeros(d_c.shape[0], dtype=np.int64)
    col = np.zeros((d_c.shape[0], 3))
    o_w, R_wc = T_w_c[:3, 3], T_w_c[:3, :3]
    for b in boxes:
        T_b_w = np.linalg.inv(b.T_w_b)
        o = T_b_w[:3, :3] @ o_w + T_b_w[:3, 3]
        d = d_c @ (T_b_w[:3, :3] @ R_wc).T
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-b.half - o) / d
            t2 = (b.half - o) / d
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tmax >= tmin) & (tmin > 0) & (tmin < best)
        if not hit.any():
            continue
        best[hit] = tmin[hit]  # along d_c with z = 1, so t is the camera depth
        label[hit] = b.label
        p = o + tmin[hit, None] * d[hit]
        if b.texture > 0:
            c = np.floor(p / b.texture).astype(np.int64)
            tex = 0.55 + 0.45 * _hash(c[:, 0], c[:, 1], c[:, 2], b.label)
        else:
            tex = np.ones(p.shape[0])
        col[hit] = b.color[None] * tex[:, None]
    rgb = np.clip(col, 0, 255).astype(np.uint8).reshape(h, w, 3)
    return rgb, best.reshape(h, w).astype(np.float32), label.reshape(h, w)


TABLE, OBJECT, TRAY, HAND, SLEEVE = 1, 2, 3, 4, 5


def demo(
    *, n: int = 40, width: int = 320, height: int = 240, seed: int = 0, noise: float = 0.001, tray: bool = True
) -> tuple[Recording, dict]:
    """A pick-and-place demonstration; returns the recording and ground truth.

    ``tray=False``: no secondary object; the object is put down on the bare table instead.

    Ground truth: ``masks`` {MaskKind: {frame: bool}}, ``t_start``, ``t_stop``, ``T_w_o`` per frame.
    """
    rng = np.random.default_rng(seed)
    K = Intrinsics(0.9 * width, 0.9 * width, width / 2 - 0.5, height / 2 - 0.5, width, height)
    T_w_c = _look_at(np.array([0.0, -0.45, 0.45]), np.array([0.0, 0.0, 0.03]))
    obj_half = np.array([0.03, 0.025, 0.05])
    start = np.array([-0.08 + 0.02 * rng.standard_normal(), 0.0, obj_half[2]])
    tray_c = np.array([0.1, 0.02, 0.015])
    end = tray_c + np.array([0, 0, 0.015 + obj_half[2]]) if tray else np.array([0.1, 0.02, obj_half[2]])
    t_grasp, t_release = int(0.3 * n), int(0.75 * n)
    poses, hand_pos = [], []
    for i in range(n):
        if i <= t_grasp:
            p, a = start.copy(), 0.0
        elif i <= t_release:
            s = (i - t_grasp) / (t_release - t_grasp)
            s = 0.5 - 0.5 * np.cos(np.pi * s)
            p = (1 - s) * start + s * end
            p[2] += 0.08 * np.sin(np.pi * s)
            a = 0.5 * s
        else:
            p, a = end.copy(), 0.5
        poses.append(_pose(_rot_z(a), p))
        # the hand: off to the side before the grasp, touching the object's -y side while held
        side = np.array([-(obj_half[0] + 0.012), -0.01, 0.01])
        if i < t_grasp:
            s = i / t_grasp
            off = (1 - s) ** 0.5 * np.array([-0.35, -0.1, 0.15])
        elif i <= t_release:
            off = np.zeros(3)
        else:
            s = (i - t_release) / max(n - 1 - t_release, 1)
            off = s * np.array([-0.2, -0.05, 0.12])
        hand_pos.append(poses[-1][:3, :3] @ side + poses[-1][:3, 3] + off)
    rgbs, depths, gt = [], [], {k: {} for k in MaskKind}
    for i in range(n):
        hp = hand_pos[i]
        R = poses[i][:3, :3]
        boxes = [
            Box(np.array([0.4, 0.4, 0.01]), _pose(np.eye(3), [0, 0, -0.01]), np.array([150, 110, 70]), 0.03, TABLE),
            Box(obj_half, poses[i], np.array([40, 90, 200]), 0.012, OBJECT),
            *(
                [Box(np.array([0.07, 0.06, 0.015]), _pose(np.eye(3), tray_c), np.array([60, 170, 60]), 0.02, TRAY)]
                if tray
                else []
            ),
            Box(np.array([0.01, 0.035, 0.04]), _pose(R, hp), np.array([222, 173, 143]), 0.0, HAND),
            Box(
                np.array([0.25, 0.025, 0.03]),
                _pose(R, hp + R @ np.array([-0.26, 0, 0.03])),
                np.array([64, 77, 115]),
                0.0,
                SLEEVE,
            ),
        ]
        rgb, depth, lab = render(boxes, K, T_w_c)
        depth[~np.isfinite(depth)] = np.nan
        depth = depth + noise * depth**2 * rng.standard_normal(depth.shape).astype(np.float32)
        depth[~np.isfinite(depth)] = np.nan
        drop = rng.random(depth.shape) < 0.01
        depth[drop] = np.nan
        rgbs.append(rgb)
        depths.append(depth)
        gt[MaskKind.OBJECT][i] = lab == OBJECT
        gt[MaskKind.SECONDARY][i] = lab == TRAY
        gt[MaskKind.HAND][i] = (lab == HAND) | (lab == SLEEVE)
    rec = Recording.from_arrays(np.stack(rgbs), np.stack(depths), K, time_steps=TimeSteps(), source="<synth>")
    T_c_w = np.linalg.inv(T_w_c)
    truth = {
        "masks": gt,
        "t_start": t_grasp,
        "t_stop": t_release,
        "T_c_o": [T_c_w @ P for P in poses],
    }
    return rec, truth


def carry_profile(n: int = 40, grasp: int = 10, release: int = 28) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame timing cues of a carry: hand-object distance d (m), object displacement x (m, a smooth
    minimum-jerk move between grasp + 1 and release - 4) and the hand's relative motion rel (px; NaN before the
    hand is seen)."""
    d = np.full(n, 0.005)
    d[:grasp] = np.linspace(0.3, 0.01, grasp)
    s = np.clip((np.arange(n) - grasp - 1) / (release - 4 - grasp - 1), 0, 1)
    x = 0.3 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    rel = np.full(n, 0.2)
    rel[4 : grasp + 1] = 8.0
    rel[:4] = np.nan
    return d, x, rel
