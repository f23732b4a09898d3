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
from dataclasses import replace

import cv2
import numpy as np

from ditto_core.camera import lift_depth, valid_depth
from ditto_core.errors import SegmentationFailed
from ditto_core.recording import MaskKind, Recording
from ditto_core.segment.articulated import (
    StaticInside,
    apply_split,
    refine_poses,
    split_parts,
    static_while_moving,
)
from ditto_core.segment.boundary import fill_dropouts, fingers_in_front, grow_into_hand, hand_band
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.hands import HandDetector, warm_up_detector
from ditto_core.segment.prompts import Prompt, check_prompts, refine_mask
from ditto_core.segment.propagate import (
    ColorModel,
    color_reclaim,
    color_veto,
    complete_edges,
    depth_squared,
    fill_pinholes,
    freeze_depth,
    grow_mask,
    render_points,
    visible_mask,
)
from ditto_core.segment.report import FrameReport, SegmentationReport, SegmentationResult
from ditto_core.segment.revealed import point_normals, reveal_back_side
from ditto_core.segment.secondary import SecondaryPick, pick_secondary
from ditto_core.segment.tabletop import plane_heights, segment_tabletop
from ditto_core.segment.timing import estimate_time_steps
from ditto_core.segment.track import (
    Track,
    above_table,
    choose_object,
    dilate_mask,
    drop_hand_steps,
    grow_to_table,
    hidden_mask,
    in_front,
    make_track,
    object_mask,
    on_surface,
    static_mask,
    subsample,
    touching,
)
from ditto_core.segment.video_pass import track_video

# the option and result types live in .config/.report; they stay importable from here
__all__ = ["SegmentConfig", "FrameReport", "SegmentationReport", "SegmentationResult", "segment_recording", "warm_up"]

Progress = Callable[[float, str], None]


def warm_up(config: SegmentConfig | None = None) -> None:
    """Pay :func:`segment_recording`'s once-per-process start-up now (~1.3 s CPU, ~2-3 s wall): mediapipe's import
    and its models' first run (:func:`~ditto_core.segment.hands.warm_up_detector`) and the lazily imported
    ``scipy.ndimage`` (the articulated split's fill). A timing that should not charge it to its first recording
    calls this first; the masks do not depend on it."""
    import scipy.ndimage  # noqa: F401

    warm_up_detector((config or SegmentConfig()).hand)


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
        InvalidConfig: a prompt on a frame the recording lacks or off its image (:func:`check_prompts`).
        SegmentationFailed: no segment stands on the table in frame 0 and no prompt names the object.
    """
    cfg = config or SegmentConfig()
    t0 = time.perf_counter()
    n = recording.num_frames
    K = recording.intrinsics
    check_prompts(prompts, num_frames=n, width=K.width, height=K.height)
    rng = np.random.default_rng(cfg.seed)
    warnings: list[str] = []

    def report(f: float, s: str) -> None:
        if progress is not None:
            progress(float(min(max(f, 0.0), 1.0)), s)

    report(0.0, "table plane and segments")
    rgb0, depth0 = recording.rgb(0), freeze_depth(recording.depth(0))
    w_start, c_start = time.perf_counter(), time.process_time()
    detector = HandDetector(cfg.hand)
    startup, startup_cpu = time.perf_counter() - w_start, time.process_time() - c_start
    try:
        hand0 = detector.detect(rgb0, depth0)
        table0 = segment_tabletop(depth0, K, cfg.table, exclude=hand0.mask if hand0.present else None)
        plane = table0.plane
        by_kind: dict[MaskKind, list[Prompt]] = {k: [] for k in MaskKind}
        later: list[Prompt] = []
        for p in prompts:
            (by_kind[p.kind] if p.frame == 0 else later).append(p)
        tracks: list[Track] = []
        forced: dict[MaskKind, np.ndarray] = {}
        for kind in (MaskKind.OBJECT, MaskKind.SECONDARY):
            if by_kind[kind]:
                m = refine_mask(rgb0, depth0, table0, by_kind[kind], exclude=hand0.mask)
                if not m.any():
                    warnings.append(f"the {kind.value} prompts selected nothing on frame 0")
                    continue
                forced[kind] = m
        for kind, m in forced.items():
            tr = make_track(m, rgb0, depth0, K, f"prompt-{kind.value}", rng, cfg)
            if tr is not None:
                tracks.append(tr)
        taken = np.zeros(depth0.shape, dtype=bool)
        for m in forced.values():
            taken |= m
        for seg in table0.segments[: cfg.max_candidates]:
            if (seg.mask & taken).sum() > 0.3 * seg.area:
                continue
            m = grow_to_table(seg.mask, table0.heights, depth0, cfg, K.fy) & ~taken & ~hand0.mask
            tr = make_track(m, rgb0, depth0, K, "auto", rng, cfg)
            if tr is not None:
                tracks.append(tr)
        if not tracks:
            raise SegmentationFailed(
                f"{recording.source}: nothing stands on the table in frame 0 "
                f"(plane inliers {plane.inlier_ratio:.0%}); give an object prompt"
            )

        video = track_video(recording, (rgb0, depth0), tracks, detector, hand0, plane, cfg, rng, report)
    finally:
        detector.close()

    hand_mask, hand_colors, rgb_cache = video.hand_mask, video.hand_colors, video.rgb_cache
    # 3. the manipulated object
    report(0.82, "choosing the manipulated object")
    obj_i = choose_object(tracks, cfg, warnings)
    obj = tracks[obj_i]
    object_source = "prompt" if obj.source == "prompt-object" else "auto"
    # articulated objects: the moving part (drawer, door) is the object, its static carcass is not
    carcass: Track | None = None
    articulated = False
    # the frames the tracking pass kept (and frame 0's): the part split, the mask pass and the re-fit read them
    cached = _with_frame_cache(recording, {0: depth0, **video.depth_cache}, rgb_cache)
    split = split_parts(cached, obj, cfg.parts)
    if split is not None:
        carcass = apply_split(split, obj, cached, rng, cfg)
        refine_poses(obj, cached, cfg.parts, rng)
        if carcass is not None:
            tracks.append(carcass)
            articulated = True
            warnings.append(
                f"the object's frame-0 segment has a static part ({int(split.static.sum())} px, a carcass): "
                f"the moving part ({int(split.moving.sum())} px) is the object"
            )

    # 4. timing
    timing = estimate_time_steps(
        np.asarray(obj.hand_distance),
        np.asarray(obj.displacement),
        cfg.timing,
        hand_motion=np.asarray(obj.hand_motion),
        speed=np.asarray(obj.speed) if len(obj.speed) == n else None,
        carried=np.isin(np.arange(n), obj.carried),
    )
    ts = timing.time_steps
    if ts.t_stop is not None and drop_hand_steps(obj, ts.t_stop):
        warnings.append(f"after the release (frame {ts.t_stop}) the object no longer follows the hand")
    if ts.t_start is None and timing.source["t_start"] != "user":
        warnings.append("the manipulated object never moved: no t_start/t_stop estimated")

    # 5. the secondary object at the last step of the manipulation
    report(0.85, "secondary object")
    t_last = ts.t_stop if ts.t_stop is not None else n - 1
    if articulated and not any(tr.source == "prompt-secondary" for tr in tracks):
        # a drawer or door moves along its joint: no object receives it, and every segment next to it is furniture
        secondary = SecondaryPick(None, float("nan"), "none")
        warnings.append("articulated object (a static carcass and a moving part): no secondary object")
    else:
        secondary = pick_secondary(recording, tracks, obj_i, t_last, video.hand_mask(t_last), plane, cfg, rng, warnings)
    sec = tracks[secondary.index] if secondary.index is not None else None
    sec_distance, secondary_source = secondary.distance, secondary.source
    # 6. masks for every frame
    masks: dict[MaskKind, dict[int, np.ndarray]] = {k: {} for k in MaskKind}
    # the background's colours (frame 0 outside the object and the hand): depth-less outline pixels of
    # this colour are the other side of the silhouette (fill_dropouts)
    bg_colors = ColorModel()
    bg_colors.add(rgb0, ~dilate_mask(obj.mask0, 2) & ~hand0.mask)
    frames: list[FrameReport] = []
    good: tuple[int, np.ndarray, int] | None = None  # last frame with a visible object: (t, points (N, 3), pixels)
    hidden: list[int] = []
    # (N, 3) frame-0 normals of an articulated part's model (reveal_back_side)
    normals = point_normals(obj.model) if carcass is not None else np.zeros((0, 3))
    inside = StaticInside(obj.mask0.shape)  # pixels seen static while the part moved (the carcass's inside)
    for t in range(n):
        report(0.87 + 0.12 * t / n, f"masks frame {t}/{n - 1}")
        depth = cached.depth(t)
        hm = hand_mask(t)
        heights = table0.heights if t == 0 else video.heights_cache.get(t)
        heights = plane_heights(depth, K, plane) if heights is None else heights
        sec_vis = sec_all = None
        if t == 0:
            om = obj.mask0 & ~hm
            sm = (sec.mask0 & ~om & ~hm) if sec is not None and sec.source != "last-frame" else None
            if sec is not None and sm is None:
                sm = static_mask(sec, depth, hm | om, cfg)
        else:
            if sec is not None and sec.source != "last-frame":
                sil, zb = render_points(sec.points_at(t), K, cfg.propagate.splat_close)
                sec_all = visible_mask(sil, zb, depth, None, cfg.propagate)  # the hand's pixels on it too
                sec_vis = sec_all & ~hm
            other = sec_vis
            if carcass is not None:
                carc = static_mask(carcass, depth, hm, cfg)
                other = carc if other is None else other | carc
            pts_t = obj.points_at(t)
            sil, zb = render_points(pts_t, K, cfg.propagate.splat_close)
            # an articulated part's other side where its frame-0 surface has turned away (a door past edge-on): on
            # the back-facing model (a thin part) even under the hand mask (the fallback's changed region swallows
            # the revealed face, whose colours the object model never saw), in front of it within a part's
            # thickness elsewhere
            rev_on, rev_front = np.zeros(depth.shape, dtype=bool), np.zeros(depth.shape, dtype=bool)
            if carcass is not None:  # a thin part about a joint; a solid's far side is no face to take
                rev_on, rev_front = reveal_back_side(
                    pts_t,
                    normals @ obj.poses[t][:3, :3].T,
                    zb,
                    depth,
                    K,
                    close=cfg.propagate.splat_close,
                    on_tolerance=cfg.reclaim_tolerance,
                    tolerance=cfg.propagate.depth_tolerance,
                    slab=cfg.reveal_slab,
                )
            if other is not None:
                rev_on, rev_front = rev_on & ~other, rev_front & ~other
            rev_front &= ~hm
            if rev_front.any():
                sil, zb = sil | rev_front, np.where(rev_front, depth, zb).astype(np.float32)
            om = object_mask(obj, t, depth, heights, hm, other, K, cfg, rendered=(sil, zb))
            if obj.colors.total and hand_colors.total:
                rgb_t = cached.rgb(t)
                vetoed = color_veto(rgb_t, om, obj.colors, hand_colors)
                # and the other way round: object-coloured pixels inside the (dilated) hand mask that lie on
                # the tracked object's rendered surface belong to it (the gaps between the fingers)
                on_obj = visible_mask(sil, zb, depth, None, cfg.propagate) & hm
                reclaim = color_veto(rgb_t, on_obj, hand_colors, obj.colors)
                # ... and pixels of the hand mask lying on the rendered surface within a tight tolerance whose
                # colour the object has too (a hand-coloured sponge, an arm mask that swallowed a pulled drawer);
                # fingers lie in front of the surface, and skin on a blue mug is not the mug's colour
                surf = on_surface(sil, zb, depth, hm, cfg.reclaim_tolerance)
                reclaim |= surf & ~color_veto(rgb_t, surf, obj.colors, hand_colors)
                # ... and clearly object-coloured blobs of the hand mask near the object, wherever the track is
                # (a ball showing between the fingers of the fist that carries it: the hand-carried track lags)
                near = dilate_mask(sil | om, cfg.reclaim_radius)
                reclaim |= color_reclaim(rgb_t, hm & near & ~om, obj.colors, hand_colors)
                reclaim |= rev_on  # neither vetoed for colour (the hand model may hold the revealed face)
                # ... the other way: object pixels clearly in front of the rendered surface next to the hand, and
                # the blobs they reach, are fingers unless clearly of the object's colours (whole fingers the
                # fallback hand mask left on the object; their shaded edges have the colours of a textured object)
                vetoed |= fingers_in_front(
                    sil,
                    zb,
                    depth,
                    rgb_t,
                    om & ~vetoed,
                    hm,
                    obj.colors,
                    hand_colors,
                    depth_margin=cfg.finger_depth,
                    reach=cfg.finger_margin,
                    ratio=cfg.finger_color_ratio,
                    reach_ratio=cfg.finger_reach_ratio,
                )
                om = (om & ~vetoed) | reclaim
                # vetoed pixels are hand only where they join the hand; elsewhere (hand-like colours of a wooden
                # base next to the object) they are just not the object
                hm = (hm | touching(vetoed, hm)) & ~reclaim
                # the dilated hand hull overlaps the object's outline by a few px: object-coloured pixels there
                # are object, except fingers lying in front of its rendered surface
                fingers = in_front(sil, zb, depth, hm, cfg.finger_depth)  # never in the band: hm loses none of them
                band = hand_band(rgb_t, om, hm, obj.colors, hand_colors, exclude=fingers)
                om, hm = om | band, hm & ~band
                # object faces frame 0 did not show (a tilted cup's end face) swallowed by the hand mask: depth-
                # continuous with the object and not clearly hand-coloured, never the static scenery the hand
                # covers (its depth is frame 0's), the secondary's surface, or fingers in front of the object
                with np.errstate(invalid="ignore"):
                    same = np.abs(depth - cached.depth(0)) < cfg.reclaim_tolerance + 0.01 * depth_squared(depth)
                keep_out = fingers | ~above_table(heights, depth, cfg) | same
                if sec_all is not None:
                    keep_out |= sec_all
                grown = grow_into_hand(om, hm, rgb_t, depth, obj.colors, hand_colors, cfg.propagate, exclude=keep_out)
                om, hm = om | grown, hm & ~grown
                # object-coloured pixels above the table next to the mask that the depth re-fit left out (the
                # lit rim of a ball emerging from the fist, where the lagging track's depth disagrees); after the
                # release anywhere connected to it (a dropped ball falls away from where its track let go)
                # Lower down (the strip of an object resting on a tray's floor below the table test's 12 mm) and
                # on the secondary's depth (that sponge's side face lies within the tolerances of the tray's floor
                # behind it), what is clearly the object's colour rather than the secondary's (without one, the
                # frame-0 background's), away from the hand (a yellow sponge fails the test against the hand)
                with np.errstate(invalid="ignore"):
                    free = valid_depth(depth) & (heights > cfg.bottom_height) & (heights < cfg.table.max_height)
                free &= ~om & ~hm
                if ts.t_stop is None or t <= ts.t_stop:
                    free &= near
                if carcass is not None:
                    # nor the carcass's inside where it still shows the surface seen static while the part moved
                    # (a door's revealed inside, of the door's grey rather than the hand's colours, that the colour
                    # test below leaves: the dark side wall; cabinet_open frame 45)
                    free &= ~carc & ~inside.still(depth, cfg.parts.depth_tolerance)
                plain = free & above_table(heights, depth, cfg)
                if other is not None:
                    plain &= ~other
                rec = color_reclaim(rgb_t, plain, obj.colors, hand_colors)
                low = free & ~plain & ~dilate_mask(hm, cfg.finger_margin)
                rec |= color_reclaim(rgb_t, low, obj.colors, sec.colors if sec is not None else bg_colors)
                if carcass is not None:
                    # and clearly the part's colours rather than the carcass's: the inside a swinging door reveals
                    # (not in the frame-0 carcass model) has the door's grey rather than the hand's colours
                    # (cabinet_open frame 45: +13 700 px of the cabinet's inside joined the door)
                    rec &= color_reclaim(rgb_t, rec, obj.colors, carcass.colors)
                om |= touching(rec, om)
                if carcass is not None:
                    # the part's inside, revealed as it is pulled out (a drawer's walls and floor: not in the frame-0
                    # model, behind the front's top edge): new surface (not the frame-0 depth) next to the part, never
                    # seen static while the part moved (the carcass's inside that a swinging door reveals), clearly
                    # of the part's colours rather than the carcass's and the hand's
                    depth0 = cached.depth(0)
                    with np.errstate(invalid="ignore"):
                        new = ~(np.abs(depth - depth0) < cfg.reclaim_tolerance + 0.01 * depth_squared(depth))
                    cand = above_table(heights, depth, cfg) & new & ~om & ~hm & ~carc
                    M = obj.poses[t] @ np.linalg.inv(obj.poses[t - 1])
                    tol = cfg.parts.depth_tolerance
                    inside.add(static_while_moving(cand, depth, cached.depth(t - 1), M, K, tol), depth)
                    cand &= ~inside.seen
                    rev = color_reclaim(rgb_t, cand, obj.colors, carcass.colors)
                    rev &= color_reclaim(rgb_t, rev, obj.colors, hand_colors)
                    # next to it across the edge's dropout ring (no depth along the front's top edge)
                    om |= touching(rev, dilate_mask(om, cfg.dropout_ring))
                lost = good is not None and om.sum() < cfg.hidden_fraction * good[2]
                if lost and ts.t_stop is not None and t > ts.t_stop:
                    # lost after the release (a dropped ball fell out of where its track let go): the largest
                    # blob clearly of the object's colours rather than the hand's and the frame-0 background's
                    with np.errstate(invalid="ignore"):
                        cand = valid_depth(depth) & (heights > cfg.bottom_height) & ~hm & ~om
                    blob = color_reclaim(rgb_t, cand, obj.colors, hand_colors)
                    blob &= color_reclaim(rgb_t, blob, obj.colors, bg_colors)
                    om |= largest_blob(blob)
            sm = None
            if sec is not None:
                if sec.source == "last-frame":
                    sm = static_mask(sec, depth, hm | om, cfg)
                else:
                    assert sec_vis is not None
                    region = above_table(heights, depth, cfg) & ~hm & ~om
                    sm = grow_mask(sec_vis & ~om, region, depth, cfg.propagate) & ~om & ~hm
        om = complete_edges(om, depth, hm)
        if obj.colors.total and hand_colors.total:  # the sensor's dropout ring, a few px wide: object-coloured
            rgb_t = cached.rgb(t)
            om = fill_dropouts(om, rgb_t, depth, obj.colors, [hand_colors, bg_colors], exclude=hm)
        om = fill_pinholes(om, cfg.max_pinhole)
        if sm is not None:
            sm = complete_edges(sm & ~om, depth, hm | om)
        hid = None
        if good is not None and om.sum() < cfg.hidden_fraction * good[2]:
            # between grasp and release the object is in the hand by definition, wherever the hand mask is
            held = ts.t_start is not None and ts.t_stop is not None and ts.t_start <= t <= ts.t_stop
            hid = hidden_mask(obj, good[0], good[1], t, hm, K, cfg, held=held, depth=depth)
        if hid is not None:  # hidden in the hand: the last visible mask moved with the object's tracked motion
            om = hid
            hidden.append(t)
            masks[MaskKind.HAND][t] = hm  # the hand is in front of it
        else:
            masks[MaskKind.HAND][t] = hm & ~om
            if om.sum() >= cfg.hidden_fraction * obj.mask0.sum():
                good = (t, subsample(lift_depth(depth, K, om)[0], 5000, rng), int(om.sum()))
        masks[MaskKind.OBJECT][t] = om
        if sm is not None:
            masks[MaskKind.SECONDARY][t] = sm
        frames.append(
            FrameReport(
                frame=t,
                hand=video.hand_src[t],
                hand_pixels=int(hm.sum()),
                hand_distance=float(obj.hand_distance[t]),
                displacement=float(obj.displacement[t]),
                object_pixels=int(om.sum()),
                secondary_pixels=int(sm.sum()) if sm is not None else 0,
                inliers=int(obj.inliers[t]),
                hidden=hid is not None,
            )
        )
    if hidden:
        warnings.append(
            f"frames {_ranges(hidden)}: the object is hidden in the hand; its mask there is the last visible one "
            "moved with the tracked (hand-carried) motion, so it covers the hand in front of it"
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
        startup_seconds=startup,
        startup_cpu_seconds=startup_cpu,
    )
    return SegmentationResult(masks=masks, time_steps=ts, report=rep)


def _with_frame_cache(
    recording: Recording, depths: dict[int, np.ndarray], rgbs: dict[int, np.ndarray] | None = None
) -> Recording:
    """``recording`` whose depth and RGB frames come from ``depths`` / ``rgbs`` (the tracking pass's) where
    they hold them; the others are loaded."""
    if not depths and not rgbs:
        return recording
    rgb_cache = rgbs or {}

    def load_depth(i: int) -> np.ndarray:
        d = depths.get(i)
        return recording.depth(i) if d is None else d

    def load_rgb(i: int) -> np.ndarray:
        c = rgb_cache.get(i)
        return recording.rgb(i) if c is None else c

    return replace(recording, load_depth=load_depth, load_rgb=load_rgb)


def largest_blob(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the largest 8-connected blob of ``mask`` (empty when the mask is)."""
    if not mask.any():
        return mask
    n, lab, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return lab == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def _ranges(frames: list[int]) -> str:
    """'3-7, 9' for [3, 4, 5, 6, 7, 9]."""
    out: list[str] = []
    start = prev = frames[0]
    for f in [*frames[1:], None]:
        if f is not None and f == prev + 1:
            prev = f
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if f is not None:
            start = prev = f
    return ", ".join(out)
