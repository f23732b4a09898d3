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
   its boundary with the hand settled by colour and depth (:mod:`.frame_masks`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from ditto_core.errors import SegmentationFailed
from ditto_core.recording import MaskKind, Recording
from ditto_core.segment.articulated import (
    apply_split,
    refine_poses,
    split_parts,
)
from ditto_core.segment.config import SegmentConfig
from ditto_core.segment.frame_masks import FrameMasker, Scene
from ditto_core.segment.hands import HandDetector, warm_up_detector
from ditto_core.segment.prompts import Prompt, check_prompts, refine_mask
from ditto_core.segment.propagate import (
    ColorModel,
    freeze_depth,
)
from ditto_core.segment.report import FrameReport, SegmentationReport, SegmentationResult, frame_ranges
from ditto_core.segment.secondary import SecondaryPick, pick_secondary
from ditto_core.segment.tabletop import segment_tabletop
from ditto_core.segment.timing import estimate_time_steps
from ditto_core.segment.track import (
    Track,
    choose_object,
    dilate_mask,
    drop_hand_steps,
    grow_to_table,
    make_track,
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
    # the background's colours (frame 0 outside the object and the hand): depth-less outline pixels of
    # this colour are the other side of the silhouette (fill_dropouts)
    bg_colors = ColorModel()
    bg_colors.add(rgb0, ~dilate_mask(obj.mask0, 2) & ~hand0.mask)
    scene = Scene(cached, plane, table0.heights, video.heights_cache, hand_mask, hand_colors, bg_colors, ts)
    masker = FrameMasker(scene, obj, sec, carcass, cfg, rng)
    masks: dict[MaskKind, dict[int, np.ndarray]] = {k: {} for k in MaskKind}
    frames: list[FrameReport] = []
    hidden: list[int] = []
    for t in range(n):
        report(0.87 + 0.12 * t / n, f"masks frame {t}/{n - 1}")
        fm = masker.frame(t)
        masks[MaskKind.OBJECT][t], masks[MaskKind.HAND][t] = fm.object, fm.hand
        if fm.secondary is not None:
            masks[MaskKind.SECONDARY][t] = fm.secondary
        if fm.hidden:
            hidden.append(t)
        frames.append(
            FrameReport(
                frame=t,
                hand=video.hand_src[t],
                hand_pixels=int(fm.hand.sum()),
                hand_distance=float(obj.hand_distance[t]),
                displacement=float(obj.displacement[t]),
                object_pixels=int(fm.object.sum()),
                secondary_pixels=int(fm.secondary.sum()) if fm.secondary is not None else 0,
                inliers=int(obj.inliers[t]),
                hidden=fm.hidden,
            )
        )
    if hidden:
        warnings.append(
            f"frames {frame_ranges(hidden)}: the object is hidden in the hand; its mask there is the last visible one "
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
