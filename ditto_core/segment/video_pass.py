"""The tracking pass over the video (paper Sec. III-A, "mask propagation"): :func:`track_video` moves every
:class:`~ditto_core.segment.track.Track` frame by frame with the flow's rigid fit (carried by the holding hand
when the hand hides it, coasting when flow loses a fast object), re-fits its pixels to depth, segments the hand
in every frame and records the per-frame hand distance, speed, displacement and hand motion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from ditto_core.recording import Recording
from ditto_core.segment.colors import ColorModel, color_reclaim, color_veto
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.frame_arrays import freeze_depth
from ditto_core.segment.hands import HandDetector, HandResult, HandSource
from ditto_core.segment.propagate import (
    DenseFlow,
    correspondences_3d,
    grow_mask,
    render_points,
    track_step,
    visible_mask,
)
from ditto_core.segment.tabletop import Plane, depth_edges, plane_heights
from ditto_core.segment.track import (
    Track,
    above_table,
    centre,
    dilate_mask,
    hand_motion_px,
    hand_points,
    held,
    nearest_distance,
)

__all__ = ["VideoPass", "track_video"]


@dataclass
class VideoPass:
    """What the tracking pass leaves besides the tracks' own per-frame records."""

    hands: list[np.ndarray]  # per frame, np.packbits of the (H, W) hand mask
    hand_src: list[HandSource]
    hand_colors: ColorModel
    rgb_cache: dict[int, np.ndarray]  # frames kept for the mask pass (when they fit in memory)
    shape: tuple[int, int]
    # with the frames: each frame's depth (H, W) and its height above the table plane (H, W) float32 metres
    depth_cache: dict[int, np.ndarray] = field(default_factory=dict)
    heights_cache: dict[int, np.ndarray] = field(default_factory=dict)

    def hand_mask(self, t: int) -> np.ndarray:
        """(H, W) bool hand mask of frame t."""
        h, w = self.shape
        return np.unpackbits(self.hands[t], count=h * w).reshape(self.shape).astype(bool)


def track_video(
    recording: Recording,
    frame0: tuple[np.ndarray, np.ndarray],
    tracks: list[Track],
    detector: HandDetector,
    hand0: HandResult,
    plane: Plane,
    cfg: SegmentConfig,
    rng: np.random.Generator,
    report: Callable[[float, str], None],
) -> VideoPass:
    """Track every segment through the video and segment the hand per frame (fills the tracks' records).

    ``frame0``: the recording's frame 0 as the caller loaded it, (H, W, 3) uint8 RGB and (H, W) depth (metres).
    """
    n = recording.num_frames
    K = recording.intrinsics
    rgb0, depth0 = frame0
    flow = DenseFlow(cfg.propagate.flow_preset, cfg.propagate.flow_scale)
    hand_colors = ColorModel()
    hand_colors.add(rgb0, hand0.mask)
    rgb_cache: dict[int, np.ndarray] = {0: rgb0}
    cache_rgb = n * rgb0.nbytes <= 512 * 2**20  # keep frames for the second pass when they fit
    depth_cache: dict[int, np.ndarray] = {}
    heights_cache: dict[int, np.ndarray] = {}
    hands: list[np.ndarray] = [np.packbits(hand0.mask)]
    hand_src: list[HandSource] = [hand0.source]
    hp0 = hand_points(hand0.mask, depth0, K, rng) if hand0.present else np.zeros((0, 3))
    hand_centre = [centre(hp0)]
    for tr in tracks:
        tr.hand_distance.append(nearest_distance(hp0, tr.sample))
        tr.hand_motion.append(float("nan"))
    prev_hand = hand0.mask
    prev_grey, prev_depth = flow.prepare(rgb0), depth0
    for t in range(1, n):
        report(0.05 + 0.75 * t / n, f"tracking frame {t}/{n - 1}")
        rgb, depth = recording.rgb(t), freeze_depth(recording.depth(t))
        if cache_rgb:
            rgb_cache[t] = rgb
        grey = flow.prepare(rgb)
        fl = flow.between(prev_grey, grey, depth.shape)
        rendered = []
        lost: set[int] = set()
        agree = np.zeros(depth.shape, dtype=bool)
        for tr in tracks:
            assert tr.vis is not None
            touched = bool(tr.hand_distance) and np.nan_to_num(tr.hand_distance[-1], nan=np.inf) < cfg.contact_distance
            prior = None
            if touched and len(tr.poses) >= 2 and np.nan_to_num(tr.speed[-1]) > cfg.coast_min_speed:
                prior = tr.poses[-1] @ np.linalg.inv(tr.poses[-2])  # the part's last step (constant velocity)
            # a touched part that moved in its last step (at least half the fit threshold) may be slowing to its stop
            slowing = (
                touched and len(tr.speed) >= 2 and np.nan_to_num(tr.speed[-1]) >= 0.5 * cfg.propagate.ransac_threshold
            )
            step = track_step(
                fl,
                prev_depth,
                depth,
                tr.vis,
                K,
                cfg.propagate,
                rng,
                prefer_moving=touched,
                prior=prior,
                slowing=slowing,
            )
            if step.inliers < cfg.carry_min_inliers and held(tr, prev_hand, cfg):
                # the hand hides the object: it moves with the hand that holds it (paper: "hand occlusions")
                last_sil = tr.sil if tr.sil is not None else tr.vis
                near = cv2.dilate(tr.vis.astype(np.uint8) | last_sil.astype(np.uint8), np.ones((41, 41), np.uint8))
                own = correspondences_3d(fl, prev_depth, depth, tr.vis, K, cfg.propagate, rng)
                carry = track_step(
                    fl,
                    prev_depth,
                    depth,
                    tr.vis | (prev_hand & near.astype(bool)),
                    K,
                    cfg.propagate,
                    rng,
                    check=(own[0], own[1]),
                )
                if carry.ok:
                    step = carry
                    tr.carried.append(t)
            tr.hand_motion.append(hand_motion_px(fl[0], prev_hand, tr.vis, prev_depth, step.T, K, rng))
            if step.ok:
                T = step.T @ tr.poses[-1]
                tr.coasting = 0
            else:
                T = tr.poses[-1]
                lost.add(id(tr))
                if len(tr.poses) >= 2 and tr.coasting < cfg.max_coast:
                    # flow lost a fast-moving object (several cm per frame): keep its last velocity
                    last = tr.poses[-1] @ np.linalg.inv(tr.poses[-2])
                    # the object's own speed (largest model-point motion), not the translation of the
                    # camera-frame step: a small rotation about the camera origin has a large translation
                    if np.nan_to_num(tr.speed[-1]) > cfg.coast_min_speed:
                        T = last @ tr.poses[-1]
                        tr.coasting += 1
                        lost.discard(id(tr))
            tr.poses.append(T)
            tr.inliers.append(step.inliers)
            sil, zb = render_points(tr.points_at(t), K, cfg.propagate.splat_close)
            tr.sil = sil
            ag = visible_mask(sil, zb, depth, None, cfg.propagate)
            veto = color_veto(rgb, ag, tr.colors, hand_colors)
            rendered.append((sil, zb, veto))
            agree |= ag & ~veto
        hand = detector.detect(rgb, depth, rgb0=rgb0, depth0=depth0, object_mask=agree, previous=prev_hand)
        # object-coloured blobs of the hand mask next to a touched object are that object (a ball between
        # the fingers): its own pixels to track, not the hand's
        taken: list[np.ndarray | None] = []
        for tr, (sil, _zb, _veto) in zip(tracks, rendered, strict=True):
            d_last = np.nan_to_num(tr.hand_distance[-1], nan=np.inf) if tr.hand_distance else np.inf
            rec = None
            if hand.present and d_last < cfg.contact_distance:
                near = dilate_mask(sil | tr.vis, cfg.reclaim_radius)
                rec = color_reclaim(rgb, hand.mask & near, tr.colors, hand_colors)
                rec = rec if rec.any() else None
            taken.append(rec)
        for rec in taken:
            if rec is not None:
                hand = replace(hand, mask=hand.mask & ~rec)
        far = ~cv2.dilate(agree.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
        hand_colors.add(rgb, hand.mask & far)
        hands.append(np.packbits(hand.mask))
        hand_src.append(hand.source)
        hp = hand_points(hand.mask, depth, K, rng) if hand.present else np.zeros((0, 3))
        hand_centre.append(centre(hp))
        heights = plane_heights(depth, K, plane)
        if cache_rgb:
            depth_cache[t], heights_cache[t] = depth, heights
        region = above_table(heights, depth, cfg) & ~hand.mask
        edges = depth_edges(depth, cfg.propagate.grow_edge)
        seeds = [visible_mask(sil, zb, depth, hand.mask | veto, cfg.propagate) for sil, zb, veto in rendered]
        seeds = [sd if rec is None else sd | rec for sd, rec in zip(seeds, taken, strict=True)]
        for i, (tr, (_sil, _zb, veto)) in enumerate(zip(tracks, rendered, strict=True)):
            others = np.zeros(depth.shape, dtype=bool)
            for j, sd in enumerate(seeds):
                if j != i:
                    others |= sd
            # re-fit to depth here too, so the tracked pixels follow surfaces the model has not seen
            tr.vis = grow_mask(seeds[i], region & ~veto & ~others, depth, cfg.propagate, edges=edges)
            cur = tr.points_at(t, "sample")
            prev = tr.sample @ tr.poses[t - 1][:3, :3].T + tr.poses[t - 1][:3, 3]
            # a lost step (no fit, no coasting) says nothing about the speed: NaN, not "at rest"
            tr.speed.append(float("nan") if id(tr) in lost else float(np.max(np.linalg.norm(cur - prev, axis=1))))
            tr.displacement.append(float(np.max(np.linalg.norm(cur - tr.sample, axis=1))))
            tr.hand_distance.append(nearest_distance(hp, cur))
        prev_grey, prev_depth, prev_hand = grey, depth, hand.mask

    shape = (int(depth0.shape[0]), int(depth0.shape[1]))
    return VideoPass(hands, hand_src, hand_colors, rgb_cache, shape, depth_cache, heights_cache)
