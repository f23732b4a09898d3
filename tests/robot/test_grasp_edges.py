"""Seen edges are no contact: on a solid mug seen from one camera, chords that pinch the rim's edge (one pad on the
top face, the other on the wall) are dropped; grasps whose weaker side is merely hidden are kept."""

from dataclasses import replace

import numpy as np

from ditto_core.camera import Intrinsics, lift_depth
from ditto_core.robot.grasp import FreeSpace, GraspConfig, sample_antipodal_grasps

R_CYL, H_CYL = 0.04, 0.096  # the pour_cup mug's body: a solid 8 cm cylinder, 9.6 cm tall
K = Intrinsics(fx=300.0, fy=300.0, cx=120.0, cy=90.0, width=240, height=180)
CFG = GraspConfig(elevations_deg=(-90.0, -65.0, -40.0), azimuths=8, rolls=6)


def _camera(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(4, 4) T_world_cam, OpenCV axes (z forward, y down), looking from ``eye`` at ``target``."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


def _render(T_wc: np.ndarray, box: tuple[float, float, float] | None = None) -> np.ndarray:
    """(H, W) depth (m, along the optical axis) of a table z = 0 with a solid cylinder (or a box of half extents
    ``box``) standing on it at the origin, by ray casting."""
    u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
    d_cam = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, dtype=float)], axis=-1).reshape(-1, 3)
    d = d_cam @ T_wc[:3, :3].T  # world ray directions, unit optical-axis component
    o = T_wc[:3, 3]
    t = np.full(len(d), np.inf)
    t_table = -o[2] / d[:, 2]
    t = np.where(t_table > 0, t_table, t)
    if box is None:
        # wall: |o + t d|_xy = r
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = 2 * (o[0] * d[:, 0] + o[1] * d[:, 1])
        c = o[0] ** 2 + o[1] ** 2 - R_CYL**2
        disc = b**2 - 4 * a * c
        tw = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
        zw = o[2] + tw * d[:, 2]
        ok = (disc > 0) & (tw > 0) & (zw >= 0) & (zw <= H_CYL)
        t = np.where(ok & (tw < t), tw, t)
        tt = (H_CYL - o[2]) / d[:, 2]
        pt = o + tt[:, None] * d
        ok = (tt > 0) & (pt[:, 0] ** 2 + pt[:, 1] ** 2 <= R_CYL**2)
        t = np.where(ok & (tt < t), tt, t)
    else:
        lo, hi = np.array([-box[0], -box[1], 0.0]), np.array([box[0], box[1], 2 * box[2]])
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        tn, tf = np.minimum(t1, t2).max(axis=1), np.maximum(t1, t2).min(axis=1)
        ok = (tn <= tf) & (tn > 0)
        t = np.where(ok & (tn < t), tn, t)
    return t.reshape(K.height, K.width).astype(np.float64)  # d has unit z in the camera: t is the depth


def _grasps(T_wc: np.ndarray, cfg: GraspConfig, box: tuple[float, float, float] | None = None):  # type: ignore[no-untyped-def]
    depth = _render(T_wc, box)
    pts, _ = lift_depth(depth, K, np.isfinite(depth))
    pw = pts @ T_wc[:3, :3].T + T_wc[:3, 3]
    obj = pw[pw[:, 2] > 0.002]
    return sample_antipodal_grasps(obj, pw, viewpoint=T_wc[:3, 3], config=cfg, free_space=FreeSpace(depth, K, T_wc))


def _rim_pinches(grasps, top: float) -> list:  # type: ignore[no-untyped-def]
    """Grasps whose closing axis climbs to the top face near the rim: one contact on the top face, one on the wall."""
    out = []
    for g in grasps:
        y = g.T_frame_tcp[:3, 1]
        ends = g.position[None] + np.array([-0.5, 0.5])[:, None] * g.width * y[None]
        if abs(y[2]) > 0.3 and ends[:, 2].max() > top - 0.004 and g.position[2] > top - 0.015:
            out.append(g)
    return out


def test_rim_edge_chords_on_a_solid_mug_are_rejected() -> None:
    T_wc = _camera(np.array([0.35, -0.45, 0.4]), np.array([0.0, 0.0, 0.05]))
    without = _grasps(T_wc, replace(CFG, reject_seen_edges=False))
    kept = _grasps(T_wc, CFG)
    assert len(_rim_pinches(without, H_CYL)) > 0  # the old rule let them through (the test can fail)
    assert _rim_pinches(kept, H_CYL) == []
    assert len(kept) < len(without)


def test_a_box_grasp_with_one_hidden_side_is_kept() -> None:
    # a sponge-sized box seen from above: top-down grasps across it have one contact on a face the camera does not
    # see (no normal in the cone there: side score 0); that is no seen edge, the rule keeps every one of them
    T_wc = _camera(np.array([0.15, -0.25, 0.7]), np.array([0.0, 0.0, 0.02]))
    box = (0.047, 0.032, 0.018)

    def one_sided_top_down(grasps):  # type: ignore[no-untyped-def]
        sel = [g for g in grasps if g.approach[2] < -0.99 and min(g.sides) == 0]
        return [(round(g.position[0], 4), round(g.position[1], 4)) for g in sel]

    before = one_sided_top_down(_grasps(T_wc, replace(CFG, reject_seen_edges=False), box))
    after = one_sided_top_down(_grasps(T_wc, CFG, box))
    assert len(before) > 0
    assert sorted(after) == sorted(before)
