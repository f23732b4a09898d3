"""``segment_recording``: hand, manipulated-object and secondary-object masks plus grasp timing.

Paper Sec. III-A without Hands23/SAM weights:

1. Frame 0 (hand-free): table plane and the segments on it (:mod:`.tabletop`); prompts may
   select or correct the object and secondary segments (:mod:`.prompts`).
2. Every segment is tracked through the video with dense flow + depth + RANSAC, and each frame's
   hand is segmented (:mod:`.propagate`, :mod:`.hands`); per frame the hand-segment 3D distance and
   each segment's displacement are recorded.
3. The manipulated object is the segment the hand touches that then moves the most.
4. ``t_start``/``t_stop`` from contact and motion (:mod:`.timing`).
5. The secondary object: at ``t_stop``, the segment nearest in 3D to the object (:mod:`.secondary`).
6. Object and secondary masks for every frame: rendered tracked model, re-fitted to the depth image,
   minus the hand.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.spatial import cKDTree

from ditto_core.camera import Intrinsics, lift_depth, lift_pixels, project_points, valid_depth
from ditto_core.errors import SegmentationFailed
from ditto_core.recording import MaskKind, Recording, TimeSteps
from ditto_core.segment.hands import HandConfig, HandDetector, HandSource
from ditto_core.segment.prompts import Prompt, refine_mask
from ditto_core.segment.propagate import (
    ColorModel,
    DenseFlow,
    PropagateConfig,
    color_veto,
    complete_edges,
    correspondences_3d,
    grow_mask,
    render_points,
    track_step,
    visible_mask,
)
from ditto_core.segment.secondary import choose_secondary
from ditto_core.segment.tabletop import TabletopConfig, depth_edges, plane_heights, segment_tabletop
from ditto_core.segment.timing import TimingConfig, TimingEstimate, estimate_time_steps

__all__ = ["SegmentConfig", "FrameReport", "SegmentationReport", "SegmentationResult", "segment_recording"]

Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class SegmentConfig:
    """Options of :func:`segment_recording` (one sub-config per stage)."""

    hand: HandConfig = field(default_factory=HandConfig)
    table: TabletopConfig = field(default_factory=TabletopConfig)
    propagate: PropagateConfig = field(default_factory=PropagateConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    max_candidates: int = 8  # track at most this many first-frame segments (largest first)
    contact_distance: float = 0.03  # m: a segment the hand comes this close to counts as touched
    min_motion: float = 0.01  # m: a segment that moves less was not manipulated
    secondary_max_distance: float = 0.05  # m: no secondary object when every segment is farther ...
    secondary_max_distance_known: float = 0.2  # m: ... except objects already there in frame 0 (a bowl poured into)
    bottom_height: float = 0.003  # m: first-frame masks grow down to this height above the table
    max_coast: int = 2  # frames a lost fast object keeps its last velocity
    coast_min_speed: float = 0.01  # m per frame: only objects moving this fast coast
    carry_min_inliers: int = 150  # fewer object inliers while held: take the motion of the holding hand
    carry_occlusion: float = 0.4  # "held": the hand covers this fraction of the rendered object and touches it
    seed: int = 0


@dataclass(frozen=True)
class FrameReport:
    """What happened on one frame."""

    frame: int
    hand: HandSource  # mediapipe | fallback | none
    hand_pixels: int
    hand_distance: float  # m to the manipulated object, NaN without a hand
    displacement: float  # m of the manipulated object from its first-frame pose
    object_pixels: int
    secondary_pixels: int
    inliers: int  # rigid-fit inliers of the object's step into this frame (0 at frame 0 / lost)


@dataclass(frozen=True)
class SegmentationReport:
    """Summary of a segmentation run (also shown in the UI)."""

    frames: list[FrameReport]
    object_source: str  # auto | prompt
    secondary_source: str  # auto | prompt | none
    candidates: int
    secondary_distance: float  # m, the heuristic's minimal distance (NaN when prompted / none)
    timing: TimingEstimate
    plane_inlier_ratio: float
    seconds: float
    warnings: list[str] = field(default_factory=list)
    # (4, 4) per frame: the tracked object's motion from frame 0 (p_t = T @ p_0, camera frame, metres)
    object_motion: list[np.ndarray] = field(default_factory=list)

    @property
    def seconds_per_frame(self) -> float:
        return self.seconds / max(len(self.frames), 1)

    def frames_without_hand(self) -> list[int]:
        return [f.frame for f in self.frames if f.hand is HandSource.NONE]


@dataclass(frozen=True)
class SegmentationResult:
    """Masks ``{kind: {frame: (H, W) bool}}`` for every frame, the timing and a report."""

    masks: dict[MaskKind, dict[int, np.ndarray]]
    time_steps: TimeSteps
    report: SegmentationReport


@dataclass
class _Track:
    """One tracked first-frame segment."""

    mask0: np.ndarray
    model: np.ndarray  # (N, 3) first-frame camera points
    sample: np.ndarray  # (S, 3) subset for distances / displacement
    source: str = "auto"  # auto | prompt-object | prompt-secondary | last-frame
    poses: list[np.ndarray] = field(default_factory=list)
    inliers: list[int] = field(default_factory=list)
    hand_distance: list[float] = field(default_factory=list)
    hand_motion: list[float] = field(default_factory=list)  # px, hand flow not explained by the object's motion
    speed: list[float] = field(default_factory=list)  # m, largest model-point motion into each frame
    displacement: list[float] = field(default_factory=list)
    vis: np.ndarray | None = None
    ref_depth: np.ndarray | None = None  # (H, W) depth of a static (last-frame) track's pixels
    colors: ColorModel = field(default_factory=ColorModel)
    sil: np.ndarray | None = None  # last rendered silhouette
    carried: list[int] = field(default_factory=list)  # frames whose motion came from the holding hand
    coasting: int = 0  # consecutive frames moved at constant velocity (flow lost)

    def points_at(self, t: int, which: str = "model") -> np.ndarray:
        T = self.poses[t]
        p = self.model if which == "model" else self.sample
        return p @ T[:3, :3].T + T[:3, 3]


def _subsample(p: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    return p if p.shape[0] <= n else p[rng.choice(p.shape[0], n, replace=False)]


def _grow_to_table(mask: np.ndarray, heights: np.ndarray, depth: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """Extend a segment down to its contact with the table (the strip below ``min_height``)."""
    with np.errstate(invalid="ignore"):
        low = valid_depth(depth) & (heights > cfg.bottom_height)
    return grow_mask(mask, low, depth, replace(cfg.propagate, grow_radius=8))


def _make_track(
    mask: np.ndarray,
    rgb: np.ndarray,
    depth: np.ndarray,
    K: Intrinsics,
    source: str,
    rng: np.random.Generator,
    cfg: SegmentConfig,
) -> _Track | None:
    pts, _ = lift_depth(depth, K, mask)
    if pts.shape[0] < 10:
        return None
    colors = ColorModel()
    colors.add(rgb, mask)
    return _Track(
        colors=colors,
        mask0=mask,
        model=_subsample(pts, cfg.propagate.model_points, rng),
        sample=_subsample(pts, 800, rng),
        source=source,
        poses=[np.eye(4)],
        inliers=[0],
        displacement=[0.0],
        speed=[0.0],
        vis=mask.copy(),
        sil=mask.copy(),
    )


def _hand_points(hand: np.ndarray, depth: np.ndarray, K: Intrinsics, rng: np.random.Generator) -> np.ndarray:
    pts, _ = lift_depth(depth, K, hand)
    return _subsample(pts, 600, rng)


def segment_recording(
    recording: Recording,
    config: SegmentConfig | None = None,
    *,
    prompts: Sequence[Prompt] = (),
    progress: Progress | None = None,
) -> SegmentationResult:
    """Segment hand, manipulated object and secondary object in every frame, and estimate the timing.

    Args:
        recording: the demonstration; frame 0 must be hand-free (the DITTO convention).
        config: options; ``config.timing.t_start_override``/``t_stop_override`` are user timings (they win).
        prompts: user prompts (:class:`~ditto_core.segment.prompts.Prompt`); frame-0 prompts select the
            object/secondary before tracking, prompts on later frames correct that frame's mask.
        progress: ``(fraction, stage)`` callback.

    Returns:
        :class:`SegmentationResult` with masks for every frame of all three kinds.

    Raises:
        SegmentationFailed: no segment stands on the table in frame 0 and no prompt names the object.
    """
    cfg = config or SegmentConfig()
    t0 = time.perf_counter()
    n = recording.num_frames
    K = recording.intrinsics
    rng = np.random.default_rng(cfg.seed)
    warnings: list[str] = []

    def report(f: float, s: str) -> None:
        if progress is not None:
            progress(float(min(max(f, 0.0), 1.0)), s)

    report(0.0, "table plane and segments")
    rgb0, depth0 = recording.rgb(0), recording.depth(0)
    detector = HandDetector(cfg.hand)
    try:
        hand0 = detector.detect(rgb0, depth0)
        table0 = segment_tabletop(depth0, K, cfg.table, exclude=hand0.mask if hand0.present else None)
        plane = table0.plane
        by_kind: dict[MaskKind, list[Prompt]] = {k: [] for k in MaskKind}
        later: list[Prompt] = []
        for p in prompts:
            (by_kind[p.kind] if p.frame == 0 else later).append(p)
        tracks: list[_Track] = []
        forced: dict[MaskKind, np.ndarray] = {}
        for kind in (MaskKind.OBJECT, MaskKind.SECONDARY):
            if by_kind[kind]:
                m = refine_mask(rgb0, depth0, table0, by_kind[kind], exclude=hand0.mask)
                if not m.any():
                    warnings.append(f"the {kind.value} prompts selected nothing on frame 0")
                    continue
                forced[kind] = m
        for kind, m in forced.items():
            tr = _make_track(m, rgb0, depth0, K, f"prompt-{kind.value}", rng, cfg)
            if tr is not None:
                tracks.append(tr)
        taken = np.zeros(depth0.shape, dtype=bool)
        for m in forced.values():
            taken |= m
        for seg in table0.segments[: cfg.max_candidates]:
            if (seg.mask & taken).sum() > 0.3 * seg.area:
                continue
            m = _grow_to_table(seg.mask, table0.heights, depth0, cfg) & ~taken & ~hand0.mask
            tr = _make_track(m, rgb0, depth0, K, "auto", rng, cfg)
            if tr is not None:
                tracks.append(tr)
        if not tracks:
            raise SegmentationFailed(
                f"{recording.source}: nothing stands on the table in frame 0 "
                f"(plane inliers {plane.inlier_ratio:.0%}); give an object prompt"
            )

        # pass 1: track every segment, segment the hand, record distances
        flow = DenseFlow(cfg.propagate.flow_preset, cfg.propagate.flow_scale)
        hand_colors = ColorModel()
        hand_colors.add(rgb0, hand0.mask)
        rgb_cache: dict[int, np.ndarray] = {0: rgb0}
        cache_rgb = n * rgb0.nbytes <= 512 * 2**20  # keep frames for the second pass when they fit
        hands: list[np.ndarray] = [np.packbits(hand0.mask)]
        hand_src: list[HandSource] = [hand0.source]
        hp0 = _hand_points(hand0.mask, depth0, K, rng) if hand0.present else np.zeros((0, 3))
        hand_centre = [_centre(hp0)]
        for tr in tracks:
            tr.hand_distance.append(_distance(hp0, tr.sample))
            tr.hand_motion.append(float("nan"))
        prev_hand = hand0.mask
        prev_rgb, prev_depth = rgb0, depth0
        for t in range(1, n):
            report(0.05 + 0.75 * t / n, f"tracking frame {t}/{n - 1}")
            rgb, depth = recording.rgb(t), recording.depth(t)
            if cache_rgb:
                rgb_cache[t] = rgb
            fl = flow(prev_rgb, rgb)
            rendered = []
            agree = np.zeros(depth.shape, dtype=bool)
            for tr in tracks:
                assert tr.vis is not None
                step = track_step(fl, prev_depth, depth, tr.vis, K, cfg.propagate, rng)
                if step.inliers < cfg.carry_min_inliers and _held(tr, prev_hand, cfg):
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
                tr.hand_motion.append(_hand_motion(fl[0], prev_hand, tr.vis, prev_depth, step.T, K, rng))
                if step.ok:
                    T = step.T @ tr.poses[-1]
                    tr.coasting = 0
                else:
                    T = tr.poses[-1]
                    if len(tr.poses) >= 2 and tr.coasting < cfg.max_coast:
                        # flow lost a fast-moving object (several cm per frame): keep its last velocity
                        last = tr.poses[-1] @ np.linalg.inv(tr.poses[-2])
                        if np.linalg.norm(last[:3, 3]) > cfg.coast_min_speed:
                            T = last @ tr.poses[-1]
                            tr.coasting += 1
                tr.poses.append(T)
                tr.inliers.append(step.inliers)
                sil, zb = render_points(tr.points_at(t), K, cfg.propagate.splat_close)
                tr.sil = sil
                ag = visible_mask(sil, zb, depth, None, cfg.propagate)
                veto = color_veto(rgb, ag, tr.colors, hand_colors)
                rendered.append((sil, zb, veto))
                agree |= ag & ~veto
            hand = detector.detect(rgb, depth, rgb0=rgb0, depth0=depth0, object_mask=agree)
            far = ~cv2.dilate(agree.astype(np.uint8), np.ones((15, 15), np.uint8)).astype(bool)
            hand_colors.add(rgb, hand.mask & far)
            hands.append(np.packbits(hand.mask))
            hand_src.append(hand.source)
            hp = _hand_points(hand.mask, depth, K, rng) if hand.present else np.zeros((0, 3))
            hand_centre.append(_centre(hp))
            region = _above(plane_heights(depth, K, plane), depth, cfg) & ~hand.mask
            edges = depth_edges(depth, cfg.propagate.grow_edge)
            seeds = [visible_mask(sil, zb, depth, hand.mask | veto, cfg.propagate) for sil, zb, veto in rendered]
            for i, (tr, (_sil, _zb, veto)) in enumerate(zip(tracks, rendered, strict=True)):
                others = np.zeros(depth.shape, dtype=bool)
                for j, sd in enumerate(seeds):
                    if j != i:
                        others |= sd
                # re-fit to depth here too, so the tracked pixels follow surfaces the model has not seen
                tr.vis = grow_mask(seeds[i], region & ~veto & ~others, depth, cfg.propagate, edges=edges)
                cur = tr.points_at(t, "sample")
                prev = tr.sample @ tr.poses[t - 1][:3, :3].T + tr.poses[t - 1][:3, 3]
                tr.speed.append(float(np.max(np.linalg.norm(cur - prev, axis=1))))
                tr.displacement.append(float(np.max(np.linalg.norm(cur - tr.sample, axis=1))))
                tr.hand_distance.append(_distance(hp, cur))
            prev_rgb, prev_depth, prev_hand = rgb, depth, hand.mask
    finally:
        detector.close()

    shape = depth0.shape

    def hand_mask(t: int) -> np.ndarray:
        return np.unpackbits(hands[t], count=shape[0] * shape[1]).reshape(shape).astype(bool)

    # 3. the manipulated object
    report(0.82, "choosing the manipulated object")
    obj_i = _choose_object(tracks, cfg, warnings)
    obj = tracks[obj_i]
    object_source = "prompt" if obj.source == "prompt-object" else "auto"

    # 4. timing
    timing = estimate_time_steps(
        np.asarray(obj.hand_distance),
        np.asarray(obj.displacement),
        cfg.timing,
        hand_motion=np.asarray(obj.hand_motion),
        speed=np.asarray(obj.speed) if len(obj.speed) == n else None,
    )
    ts = timing.time_steps
    if ts.t_start is None and timing.source["t_start"] != "user":
        warnings.append("the manipulated object never moved: no t_start/t_stop estimated")

    # 5. the secondary object at the last step of the manipulation
    report(0.85, "secondary object")
    t_last = ts.t_stop if ts.t_stop is not None else n - 1
    sec_i: int | None = next((i for i, tr in enumerate(tracks) if tr.source == "prompt-secondary"), None)
    sec_distance = float("nan")
    secondary_source = "prompt" if sec_i is not None else "none"
    if sec_i is None:
        depth_l = recording.depth(t_last)
        hand_l = hand_mask(t_last)
        heights_l = plane_heights(depth_l, K, plane)
        obj_l = _object_mask(obj, t_last, depth_l, heights_l, hand_l, None, K, cfg)
        excl = hand_l | cv2.dilate(obj_l.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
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
        choice = choose_secondary(segs_l, depth_l, K, obj_pts, max_distance=np.inf, seed=cfg.seed)
        d = choice.distances
        known = [j for j in range(len(segs_l)) if owner[j] is not None and d[j] <= cfg.secondary_max_distance_known]
        other = [j for j in range(len(segs_l)) if d[j] <= cfg.secondary_max_distance]
        pick = min(known, key=lambda j: d[j]) if known else (min(other, key=lambda j: d[j]) if other else None)
        if pick is not None:
            seg_mask = segs_l[pick]
            sec_distance = float(d[pick])
            secondary_source = "auto"
            if owner[pick] is not None:
                sec_i = owner[pick]
            else:  # not a first-frame segment (e.g. merged with the object there): a static last-frame mask
                tr_new = _make_track(seg_mask, recording.rgb(t_last), depth_l, K, "last-frame", rng, cfg)
                if tr_new is not None:
                    tr_new.poses = [np.eye(4)] * n
                    tr_new.ref_depth = np.where(seg_mask, depth_l, np.inf).astype(np.float32)
                    tracks.append(tr_new)
                    sec_i = len(tracks) - 1
                    warnings.append("the secondary object was not a separate segment in frame 0")
    sec = tracks[sec_i] if sec_i is not None else None

    # 6. masks for every frame
    masks: dict[MaskKind, dict[int, np.ndarray]] = {k: {} for k in MaskKind}
    frames: list[FrameReport] = []
    for t in range(n):
        report(0.87 + 0.12 * t / n, f"masks frame {t}/{n - 1}")
        depth = depth0 if t == 0 else recording.depth(t)
        hm = hand_mask(t)
        heights = table0.heights if t == 0 else plane_heights(depth, K, plane)
        sec_vis = None
        if t == 0:
            om = obj.mask0 & ~hm
            sm = (sec.mask0 & ~om & ~hm) if sec is not None and sec.source != "last-frame" else None
            if sec is not None and sm is None:
                sm = _static_mask(sec, depth, hm | om, cfg)
        else:
            if sec is not None and sec.source != "last-frame":
                sil, zb = render_points(sec.points_at(t), K, cfg.propagate.splat_close)
                sec_vis = visible_mask(sil, zb, depth, hm, cfg.propagate)
            om = _object_mask(obj, t, depth, heights, hm, sec_vis, K, cfg)
            if obj.colors.total and hand_colors.total:
                rgb_t = rgb_cache[t] if t in rgb_cache else recording.rgb(t)
                vetoed = color_veto(rgb_t, om, obj.colors, hand_colors)
                # and the other way round: object-coloured pixels inside the (dilated) hand mask that lie on
                # the tracked object's rendered surface belong to it (the gaps between the fingers)
                sil, zb = render_points(obj.points_at(t), K, cfg.propagate.splat_close)
                on_obj = visible_mask(sil, zb, depth, None, cfg.propagate) & hm
                reclaim = color_veto(rgb_t, on_obj, hand_colors, obj.colors)
                om = (om & ~vetoed) | reclaim
                hm = (hm | vetoed) & ~reclaim
            sm = None
            if sec is not None:
                if sec.source == "last-frame":
                    sm = _static_mask(sec, depth, hm | om, cfg)
                else:
                    assert sec_vis is not None
                    region = _above(heights, depth, cfg) & ~hm & ~om
                    sm = grow_mask(sec_vis & ~om, region, depth, cfg.propagate) & ~om & ~hm
        om = complete_edges(om, depth, hm)
        if sm is not None:
            sm = complete_edges(sm & ~om, depth, hm | om)
        masks[MaskKind.OBJECT][t] = om
        masks[MaskKind.HAND][t] = hm & ~om
        if sm is not None:
            masks[MaskKind.SECONDARY][t] = sm
        frames.append(
            FrameReport(
                frame=t,
                hand=hand_src[t],
                hand_pixels=int(hm.sum()),
                hand_distance=float(obj.hand_distance[t]),
                displacement=float(obj.displacement[t]),
                object_pixels=int(om.sum()),
                secondary_pixels=int(sm.sum()) if sm is not None else 0,
                inliers=int(obj.inliers[t]),
            )
        )

    # prompts on later frames correct that frame only
    for p_frame in sorted({p.frame for p in later}):
        if not 0 <= p_frame < n:
            warnings.append(f"prompt on frame {p_frame} ignored: the recording has {n} frames")
            continue
        rgb_f, depth_f = recording.rgb(p_frame), recording.depth(p_frame)
        hm = masks[MaskKind.HAND][p_frame]
        table_f = segment_tabletop(depth_f, K, cfg.table, plane=plane, exclude=hm)
        for kind in MaskKind:
            ps = [p for p in later if p.frame == p_frame and p.kind == kind]
            if ps:
                masks[kind][p_frame] = refine_mask(
                    rgb_f,
                    depth_f,
                    table_f,
                    ps,
                    masks[kind].get(p_frame),
                    exclude=None if kind is MaskKind.HAND else hm,
                )
    for t, fr in enumerate(frames):
        if fr.object_pixels == 0:
            warnings.append(f"frame {t}: the object mask is empty (fully occluded or lost)")
    report(1.0, "done")
    rep = SegmentationReport(
        frames=frames,
        object_source=object_source,
        secondary_source=secondary_source,
        candidates=len(tracks),
        secondary_distance=sec_distance,
        timing=timing,
        plane_inlier_ratio=float(plane.inlier_ratio),
        seconds=time.perf_counter() - t0,
        warnings=warnings,
        object_motion=[np.asarray(T) for T in obj.poses],
    )
    return SegmentationResult(masks=masks, time_steps=ts, report=rep)


def _held(tr: _Track, hand: np.ndarray, cfg: SegmentConfig) -> bool:
    """Whether the hand touches the track (last distance) and hides a good part of it."""
    if tr.sil is None or not hand.any() or not tr.hand_distance:
        return False
    d = tr.hand_distance[-1]
    if not np.isfinite(d) or d > cfg.contact_distance:
        return False
    area = float(tr.sil.sum())
    return area > 0 and float((tr.sil & hand).sum()) >= cfg.carry_occlusion * area


def _hand_motion(
    flow: np.ndarray,
    hand: np.ndarray,
    vis: np.ndarray,
    depth: np.ndarray,
    M: np.ndarray,
    K: Intrinsics,
    rng: np.random.Generator,
    ring: int = 31,
) -> float:
    """Median px of the hand's flow near an object that the object's rigid step ``M`` does not explain.

    Near zero while the hand holds the object (they move as one), large once it lets go and retracts.
    NaN when no hand pixel with depth is near the object.
    """
    if not hand.any() or not vis.any():
        return float("nan")
    near = cv2.dilate(vis.astype(np.uint8), np.ones((ring, ring), np.uint8)).astype(bool)
    vs, us = np.nonzero(hand & near & valid_depth(depth))
    if us.size < 10:
        return float("nan")
    if us.size > 400:
        sel = rng.choice(us.size, 400, replace=False)
        vs, us = vs[sel], us[sel]
    uv = np.stack([us, vs], axis=1).astype(np.float64)
    X = lift_pixels(uv, depth[vs, us], K)
    pred = project_points(X @ M[:3, :3].T + M[:3, 3], K)
    actual = uv + flow[vs, us].astype(np.float64)
    return float(np.nanmedian(np.linalg.norm(actual - pred, axis=1)))


def _centre(points: np.ndarray) -> np.ndarray:
    """(3,) median of (N, 3) points, NaN when empty."""
    return np.median(points, axis=0) if points.shape[0] else np.full(3, np.nan)


def _hand_in_object(tr: _Track, hand_centre: list[np.ndarray]) -> np.ndarray:
    """(N, 3) the hand centre in the object's first-frame coordinates per frame (constant while held)."""
    out = np.full((len(hand_centre), 3), np.nan)
    for t, h in enumerate(hand_centre):
        T = tr.poses[t]
        out[t] = T[:3, :3].T @ (h - T[:3, 3])
    return out


def _distance(hand_points: np.ndarray, points: np.ndarray) -> float:
    if hand_points.shape[0] == 0 or points.shape[0] == 0:
        return float("nan")
    d, _ = cKDTree(hand_points).query(points, k=1)
    return float(np.min(d))


def _above(heights: np.ndarray, depth: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        thr = cfg.table.min_height + cfg.table.height_noise * np.nan_to_num(depth) ** 2
        return (heights > thr) & (heights < cfg.table.max_height)


def _object_mask(
    tr: _Track,
    t: int,
    depth: np.ndarray,
    heights: np.ndarray,
    hand: np.ndarray,
    other: np.ndarray | None,
    K: Intrinsics,
    cfg: SegmentConfig,
) -> np.ndarray:
    """Rendered model at frame t, re-fitted to depth: visible pixels plus depth-continuous growth, no hand."""
    if t == 0:
        return tr.mask0 & ~hand
    sil, zb = render_points(tr.points_at(t), K, cfg.propagate.splat_close)
    vis = visible_mask(sil, zb, depth, hand, cfg.propagate)
    region = _above(heights, depth, cfg) & ~hand
    if other is not None:
        region &= ~other
    return grow_mask(vis, region, depth, cfg.propagate) & ~hand


def _static_mask(tr: _Track, depth: np.ndarray, exclude: np.ndarray, cfg: SegmentConfig) -> np.ndarray:
    """A static object's mask: its reference pixels where the depth still agrees (not occluded)."""
    ref = tr.mask0
    z = tr.ref_depth if tr.ref_depth is not None else np.full(depth.shape, np.inf, dtype=np.float32)
    return visible_mask(ref, z, depth, exclude, cfg.propagate) | (ref & ~valid_depth(depth) & ~exclude)


def _choose_object(tracks: list[_Track], cfg: SegmentConfig, warnings: list[str]) -> int:
    """The prompted object, else the touched segment that moved the most, else the most moved one."""
    for i, tr in enumerate(tracks):
        if tr.source == "prompt-object":
            return i
    cands = [i for i, tr in enumerate(tracks) if tr.source != "prompt-secondary"]
    if not cands:
        raise SegmentationFailed("only a secondary object was prompted and nothing else stands on the table")
    moved = {i: max(tracks[i].displacement) for i in cands}
    touched = {i: np.nanmin(np.asarray(tracks[i].hand_distance + [np.inf])) for i in cands}
    ok = [i for i in cands if touched[i] < cfg.contact_distance and moved[i] >= cfg.min_motion]
    if ok:
        return max(ok, key=lambda i: moved[i])
    movers = [i for i in cands if moved[i] >= cfg.min_motion]
    if movers:
        warnings.append("no moving segment was touched by a detected hand; took the one that moved most")
        return max(movers, key=lambda i: moved[i])
    warnings.append("no segment moved; took the one the hand came closest to (or the largest)")
    return min(cands, key=lambda i: (touched[i], -tracks[i].mask0.sum()))
