"""The secondary object (container, target) by the paper's appendix heuristic.

Appendix "Secondary Object Segmentation": at the last time step of the manipulation, segment the
whole image (SAM there, the tabletop segments here), lift every segment to 3D and take the one with
the smallest minimal distance to the manipulated object's point cloud (0 when they touch).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ditto_core.camera import Intrinsics, lift_depth
from ditto_core.recording import Recording
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.frame_arrays import depth_squared
from ditto_core.segment.propagate import render_points
from ditto_core.segment.tabletop import Plane, plane_heights, segment_tabletop
from ditto_core.segment.track import Track, make_track, object_mask

__all__ = ["SecondaryChoice", "SecondaryPick", "min_distance", "choose_secondary", "pick_secondary"]


@dataclass(frozen=True)
class SecondaryChoice:
    """Result of :func:`choose_secondary`.

    Attributes:
        index: index into the given segment masks of the chosen one, or None (no segment close enough).
        distances: (S,) metres, minimal 3D distance of every segment to the object (inf if no depth).
    """

    index: int | None
    distances: np.ndarray


def min_distance(points_a: np.ndarray, points_b: np.ndarray) -> float:
    """Smallest Euclidean distance in metres between two (N, 3) / (M, 3) point sets (inf if one is empty)."""
    a = np.asarray(points_a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(points_b, dtype=np.float64).reshape(-1, 3)
    a, b = a[np.isfinite(a).all(1)], b[np.isfinite(b).all(1)]
    if a.shape[0] == 0 or b.shape[0] == 0:
        return float("inf")
    d, _ = cKDTree(a).query(b, k=1)
    return float(np.min(d))


def _subsample(p: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return p if p.shape[0] <= n else p[rng.choice(p.shape[0], n, replace=False)]


def choose_secondary(
    segment_masks: Sequence[np.ndarray],
    depth: np.ndarray,
    K: Intrinsics,
    object_points: np.ndarray,
    *,
    max_distance: float = 0.05,
    max_points: int = 4000,
    seed: int = 0,
    static: np.ndarray | None = None,
) -> SecondaryChoice:
    """Pick the segment nearest in 3D to the manipulated object (paper appendix heuristic).

    Args:
        segment_masks: (H, W) bool masks of the candidate segments at the last step (object and hand removed).
        depth: (H, W) float metres of that frame.
        K: intrinsics.
        object_points: (N, 3) metres, camera frame, the manipulated object's points at that frame.
        max_distance: metres; when every segment is farther, there is no secondary object (e.g. re-orienting).
        static: (H, W) bool, optional: pixels showing the same surface as in the hand-free frame 0. Given, a
            segment's distance is measured on its static pixels only: a target is static scenery, and a few
            pixels of the object or the arm that a segment took at a depth edge (mixed depth) would otherwise
            set its distance (paperroll held-out demo_2: 4 of the wall's 13449 px at the roll's depth, 8 mm
            from it, the wall 0.4 m behind).
    """
    rng = np.random.default_rng(seed)
    obj = _subsample(np.asarray(object_points, dtype=np.float64).reshape(-1, 3), max_points, rng)
    dists = np.full(len(segment_masks), np.inf)
    for i, m in enumerate(segment_masks):
        pts, _ = lift_depth(depth, K, m if static is None else m & static)
        dists[i] = min_distance(obj, _subsample(pts, max_points, rng))
    if dists.size == 0 or not np.isfinite(dists).any():
        return SecondaryChoice(None, dists)
    best = int(np.argmin(dists))
    return SecondaryChoice(best if dists[best] <= max_distance else None, dists)


@dataclass(frozen=True)
class SecondaryPick:
    """Result of :func:`pick_secondary`: ``index`` into the tracks (None: no secondary object)."""

    index: int | None
    distance: float  # m, the heuristic's minimal distance (NaN when prompted / none)
    source: str  # auto | prompt | none


def pick_secondary(
    recording: Recording,
    tracks: list[Track],
    obj_i: int,
    t_last: int,
    hand: np.ndarray,
    plane: Plane,
    cfg: SegmentConfig,
    rng: np.random.Generator,
    warnings: list[str],
) -> SecondaryPick:
    """The secondary object at the last step ``t_last`` (appendix heuristic); may append a track.

    ``hand``: (H, W) bool hand mask of frame ``t_last``. A prompted secondary wins. Otherwise the
    nearest *plausible* segment: a target is static scenery the object ended on, in or near, so a
    segment is rejected when it is the static carcass of the (articulated) object (a part of the
    object's own frame-0 cluster), or when it was not there in the hand-free frame 0 (its surface is
    new: the moved object itself or the arm), or when it is farther than ``secondary_max_distance``
    (``secondary_max_distance_known`` for a separate frame-0 segment, e.g. a bowl poured into).
    None of them left: no secondary object (re-orienting a roll, opening a drawer). A segment that
    was not a separate frame-0 segment becomes a static "last-frame" track appended to ``tracks``. A frame-0
    segment whose surface still shows frame 0's depth (``secondary_static_fraction`` of its visible frame-0
    pixels) is static scenery: its track's poses are reset to its frame-0 pose.
    """
    n = recording.num_frames
    K = recording.intrinsics
    obj = tracks[obj_i]
    sec_i: int | None = next((i for i, tr in enumerate(tracks) if tr.source == "prompt-secondary"), None)
    if sec_i is not None:
        return SecondaryPick(sec_i, float("nan"), "prompt")
    depth_l = recording.depth(t_last)
    depth_0 = recording.depth(0)
    heights_l = plane_heights(depth_l, K, plane)
    obj_l = object_mask(obj, t_last, depth_l, heights_l, hand, None, K, cfg)
    excl = hand | cv2.dilate(obj_l.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    table_l = segment_tabletop(depth_l, K, cfg.table, plane=plane, exclude=excl)
    obj_pts = np.concatenate([obj.points_at(t_last, "sample"), lift_depth(depth_l, K, obj_l)[0]])
    segs_l = [sg.mask for sg in table_l.segments]
    # which first-frame object each last-step segment is (objects present from the start are preferred)
    sils = {
        i: render_points(tr.points_at(t_last), K, cfg.propagate.splat_close)[0]
        for i, tr in enumerate(tracks)
        if i != obj_i
    }
    owner: list[int | None] = []
    for m in segs_l:
        ov = {i: float((sil & m).sum()) / max(float(m.sum()), 1.0) for i, sil in sils.items()}
        best = max(ov, key=lambda i: ov[i]) if ov else None
        owner.append(best if best is not None and ov[best] >= 0.3 else None)
    with np.errstate(invalid="ignore"):
        tol = cfg.propagate.depth_tolerance + 0.02 * depth_squared(depth_l)
        unchanged = np.abs(depth_l - depth_0) < tol  # the same surface as in the hand-free frame 0
    # the distance to a segment's static pixels (a target is static scenery: not its pixels taken at a depth edge)
    choice = choose_secondary(segs_l, depth_l, K, obj_pts, max_distance=np.inf, seed=cfg.seed, static=unchanged)
    d = choice.distances
    rejected: list[str] = []

    def plausible(j: int) -> bool:
        m = segs_l[j]
        area = max(float(m.sum()), 1.0)
        o = owner[j]
        if o is not None:
            if tracks[o].role == "carcass":
                rejected.append("the static carcass of the manipulated object")
                return False
            return bool(d[j] <= cfg.secondary_max_distance_known)
        if d[j] > cfg.secondary_max_distance:
            return False
        if (
            float((m & obj.mask0).sum()) / area >= cfg.secondary_own_cluster
            and float((m & unchanged).sum()) / area >= 0.5
        ):
            rejected.append("part of the manipulated object's frame-0 segment that stayed (a carcass or support)")
            return False
        if float((m & unchanged).sum()) / area < cfg.secondary_static_fraction:
            rejected.append("not there in frame 0 (the moved object or the arm)")
            return False
        return True

    ok = [j for j in range(len(segs_l)) if np.isfinite(d[j]) and plausible(j)]
    known = [j for j in ok if owner[j] is not None]
    pick = min(known, key=lambda j: d[j]) if known else (min(ok, key=lambda j: d[j]) if ok else None)
    if pick is None:
        if rejected:
            warnings.append(f"no secondary object: the nearest segment was {rejected[0]}")
        return SecondaryPick(None, float("nan"), "none")
    o_pick = owner[pick]
    if o_pick is not None:
        # static scenery (its frame-0 surface, where the hand and the object leave it visible, still shows frame
        # 0's depth): it did not move, whatever steps its track took from the flow of the hand and the object over
        # it (hanoi_ring seed-23 demo_1: the peg's track 37 mm off after the ring was pushed down over it)
        sec = tracks[o_pick]
        seen = sec.mask0 & ~excl
        if seen.any() and float((seen & unchanged).sum()) / float(seen.sum()) >= cfg.secondary_static_fraction:
            sec.poses = [np.eye(4)] * n
        return SecondaryPick(o_pick, float(d[pick]), "auto")
    # not a first-frame segment (e.g. merged with the object there): a static last-frame mask
    seg_mask = segs_l[pick]
    tr_new = make_track(seg_mask, recording.rgb(t_last), depth_l, K, "last-frame", rng, cfg)
    if tr_new is None:
        return SecondaryPick(None, float("nan"), "none")
    tr_new.poses = [np.eye(4)] * n
    tr_new.ref_depth = np.where(seg_mask, depth_l, np.inf).astype(np.float32)
    tracks.append(tr_new)
    warnings.append("the secondary object was not a separate segment in frame 0")
    return SecondaryPick(len(tracks) - 1, float(d[pick]), "auto")
