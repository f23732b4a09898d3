"""The live object mask: the manipulated object's pixels in the live RGB-D frame, from the warp and the live depth
only, told apart from what it touches with the demonstration's start frame and object mask.

Moved out of :mod:`ditto_core.sim.run` (which re-exports the public names).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ditto_core.camera import lift_depth, project_points
from ditto_core.documents import WarpedDocument
from ditto_core.errors import SegmentationFailed

__all__ = ["DemoView", "demo_object_view", "demo_labels", "live_object_mask"]


def _flood(tree: Any, coords: np.ndarray, added: np.ndarray, front: np.ndarray, link: float, *, rounds: int) -> None:
    """Breadth-first growth over link-sized shells: marks in ``added`` (N,) every point of ``coords`` (N, 3), the
    points of ``tree`` (a cKDTree over ``coords``), reachable from the (M, 3) ``front`` in steps of at most ``link``
    metres, for at most ``rounds`` shells. ``added`` is updated in place."""
    for _ in range(rounds):
        if len(front) == 0:
            break
        hits = {j for lst in tree.query_ball_point(front, link) for j in lst}
        new = np.array(sorted(j for j in hits if not added[j]), dtype=np.int64)
        if len(new) == 0:
            break
        added[new] = True
        front = coords[new]


def _grow_3d(
    depth: np.ndarray, K: object, seed: np.ndarray, above: np.ndarray, centre: np.ndarray, *, radius: float, link: float
) -> np.ndarray:
    """``seed`` (H, W) grown over the ``above``-table pixels whose 3D points lie within ``link`` metres of it
    (and within ``radius`` of ``centre``).

    The image-space components of the tabletop segmentation split a part that stands off its body at a
    depth edge (a drawer's bar handle in front of the panel, held by two thin standoffs): in 3D the
    parts touch, so they are one rigid object and belong to the grasp's object cloud.
    """
    from scipy.spatial import cKDTree

    cand = above & ~seed
    pc, pixc = lift_depth(depth, K, cand)  # type: ignore[arg-type]
    ps, _ = lift_depth(depth, K, seed)  # type: ignore[arg-type]
    near = np.linalg.norm(pc - centre, axis=1) < radius
    pc, pixc = pc[near], pixc[near]
    if len(pc) == 0 or len(ps) == 0:
        return seed
    out = seed.copy()
    added = np.zeros(len(pc), dtype=bool)
    tree_c = cKDTree(pc)
    front = ps[np.linalg.norm(ps - centre, axis=1) < radius + link]
    _flood(tree_c, pc, added, front, link, rounds=50)
    out[pixc[added, 1], pixc[added, 0]] = True
    return out


@dataclass(frozen=True)
class DemoView:
    """The demonstration's start frame as the robot uses it: (H, W) depth in metres, the (H, W) bool
    object mask, the intrinsics."""

    depth: np.ndarray
    mask: np.ndarray
    K: Any


def demo_object_view(
    recording: Any, traj: Any, *, free_margin: float = 0.015, min_motion: float = 0.03
) -> DemoView | None:
    """The demonstration's start frame with its object mask, less the pixels that do not move with the object.

    A segmented demo mask can hold more than the object (a drawer segmented together with its carcass):
    each mask point is moved by the object's motion from the first to the last TRAJ pose and checked
    against the depth of that last frame; a point that lands in space observed to be free
    (``free_margin`` metres in front of the observed surface) did not move with the object and leaves the
    mask. Points hidden in the last frame (behind the hand) stay. Skipped when the motion moves the
    points less than ``min_motion``. None when the demonstration has no object mask in the start frame.
    """
    from ditto_core.recording import MaskKind

    frame = int(traj.start_frame)
    m = recording.mask(MaskKind.OBJECT, frame)
    if m is None or not np.any(m):
        return None
    K = recording.intrinsics
    depth = np.asarray(recording.depth(frame), dtype=np.float64)
    mask = np.asarray(m, dtype=bool) & np.isfinite(depth) & (depth > 0)
    pts, pix = lift_depth(depth, K, mask)
    if len(pts) < 30:
        return None
    P = traj.poses()
    moved = _transform(P[-1] @ np.linalg.inv(P[0]), pts)
    if float(np.median(np.linalg.norm(moved - pts, axis=1))) >= min_motion:
        free = _in_free_space(
            moved, np.asarray(recording.depth(int(traj.frames[-1])), dtype=np.float64), K, free_margin
        )
        if (~free).sum() >= 30:
            mask = mask.copy()
            mask[pix[free, 1], pix[free, 0]] = False
    return DemoView(depth=depth, mask=mask, K=K)


def _project(p: np.ndarray, K: Any, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel columns, rows (int) and an inside-the-image flag of (N, 3) camera-frame points."""
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(K.fx * p[:, 0] / z + K.cx)
        v = np.round(K.fy * p[:, 1] / z + K.cy)
    inside = (z > 0) & np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < shape[1]) & (v >= 0) & (v < shape[0])
    return np.where(inside, u, 0).astype(int), np.where(inside, v, 0).astype(int), inside


def _in_free_space(p: np.ndarray, depth: np.ndarray, K: Any, margin: float) -> np.ndarray:
    """(N,) bool: the points lie more than ``margin`` in front of the surface ``depth`` observes."""
    u, v, inside = _project(p, K, depth.shape)
    d = depth[v, u]
    return inside & np.isfinite(d) & (d > 0) & (p[:, 2] < d - margin)


def demo_labels(points: np.ndarray, view: DemoView, T_live_demo: np.ndarray, *, margin: float = 0.01) -> np.ndarray:
    """(N,) int8 for (N, 3) live-camera points: 1 where the demonstration saw the object there (the point moved
    into the demo frame by ``T_live_demo``^-1 lies on the demo's surface inside its object mask), -1 where it
    saw something else or free space, 0 where it could not see (hidden behind the observed surface, outside
    the image, no depth). The object mask is widened by 3 pixels so silhouette pixels are not 'something else'.
    """
    from scipy.ndimage import binary_dilation

    q = _transform(np.linalg.inv(np.asarray(T_live_demo, dtype=np.float64)), np.asarray(points, dtype=np.float64))
    u, v, inside = _project(q, view.K, view.depth.shape)
    d = view.depth[v, u]
    seen = inside & np.isfinite(d) & (d > 0)
    wide = binary_dilation(view.mask, iterations=3)[v, u]
    on = seen & (np.abs(q[:, 2] - d) <= margin)
    free = seen & (q[:, 2] < d - margin)
    out = np.zeros(len(q), dtype=np.int8)
    out[on & view.mask[v, u]] = 1
    out[(on | free) & ~wide] = -1
    return out


def _grow_labelled(points: np.ndarray, labels: np.ndarray, link: float) -> np.ndarray:
    """(N,) bool: the points reached from the label-1 points by ``link``-metre steps over points not labelled -1."""
    from scipy.spatial import cKDTree

    ok = labels >= 0
    idx = np.nonzero(ok)[0]
    tree = cKDTree(points[idx])
    added = np.zeros(len(idx), dtype=bool)
    added[labels[idx] == 1] = True
    _flood(tree, points[idx], added, points[idx[added]], link, rounds=300)
    out = np.zeros(len(points), dtype=bool)
    out[idx[added]] = True
    return out


def live_object_mask(
    depth: np.ndarray,
    K: object,
    warped: WarpedDocument,
    *,
    radius: float = 0.15,
    link: float = 0.01,
    demo: DemoView | None = None,
    demo_margin: float = 0.01,
) -> np.ndarray:
    """(H, W) bool mask of the manipulated object in the live frame, from the warp and the live depth only.

    The tabletop segment under the warped object centre, grown in 3D over points above the table that
    touch it (``link`` metres) within ``radius`` of the centre.

    ``demo``: the demonstration's start frame and object mask (:func:`demo_object_view`). Each mask point is
    moved into the demo frame by the warp's ``T_live_demo_object`` and labelled by what the demonstration saw
    there (:func:`demo_labels`); the mask keeps the points connected to demo-object points without crossing
    points the demonstration saw as something else (a drawer's carcass, the container the object
    touches), and the points the demonstration could not see (the object's far side) when they connect.

    Raises :class:`SegmentationFailed` when nothing stands on the table near the warped object centre.
    """
    from ditto_core.segment.tabletop import TabletopConfig, segment_tabletop

    c = np.asarray(warped.T_cam_object[0], dtype=np.float64)[:3, 3]
    uv = project_points(c[None], K)[0]  # type: ignore[arg-type]
    tab = segment_tabletop(depth, K, TabletopConfig(min_area=1e-4))  # type: ignore[arg-type]
    seg = tab.segment_at(float(uv[0]), float(uv[1]), radius=25) if np.all(np.isfinite(uv)) else None
    base = seg.mask if seg is not None else tab.above
    if seg is not None:
        base = _grow_3d(depth, K, base, tab.above, c, radius=radius, link=link)
    pts, pix = lift_depth(depth, K, base)  # type: ignore[arg-type]
    keep = np.linalg.norm(pts - c, axis=1) < radius
    if warped.object_box_live is not None:
        x0, y0, x1, y1 = warped.object_box_live
        m = 12  # pixels of slack around the re-detection box
        keep &= (pix[:, 0] >= x0 - m) & (pix[:, 0] <= x1 + m) & (pix[:, 1] >= y0 - m) & (pix[:, 1] <= y1 + m)
    mask = np.zeros(depth.shape, dtype=bool)
    mask[pix[keep, 1], pix[keep, 0]] = True
    if demo is not None and keep.sum() >= 30:
        kp, kpix = pts[keep], pix[keep]
        labels = demo_labels(kp, demo, np.asarray(warped.T_live_demo_object), margin=demo_margin)
        if (labels == 1).sum() >= 30:
            sel = _grow_labelled(kp, labels, link=0.006)
            if sel.sum() >= 30:
                mask = np.zeros(depth.shape, dtype=bool)
                mask[kpix[sel, 1], kpix[sel, 0]] = True
    if mask.sum() < 30:
        raise SegmentationFailed(
            f"no object found on the table within {radius * 100:.0f} cm of the warped object centre "
            f"({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m (camera frame)"
        )
    return mask


def _transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]
