"""Demonstration trajectory extraction (paper Sec. III-A, "Object Pose Extraction" and "Hand Position Extraction").

Sample T frames evenly between ``t_start`` and ``t_stop`` (bad frames replaced by the next good one, the
paper's manual discard step); for each consecutive pair, correspondences inside the object mask (DIS flow by
default, RAFT's role in the paper) are lifted to 3D with the depth images and a RANSAC + SVD rigid fit gives
the camera-frame motion ``M_t`` with ``p(t+1) = M_t p(t)``; chaining gives ``T_cam_object``. The object frame
has its origin at the object's point centroid in the first sampled frame and the camera's orientation. The
hand position is the hand-mask centre at ``t_start``, lifted with depth and expressed in the object frame.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ditto_core.camera import Intrinsics, lift_depth, lift_pixels
from ditto_core.correspondence.base import CorrespondenceMethod
from ditto_core.direct_alignment import motion_change, photometric_agreement, refine_motion_direct
from ditto_core.documents import IntrinsicsDoc, StepMetrics, TrajDocument, as_nested
from ditto_core.errors import InvalidRecording, TrackingFailed
from ditto_core.extract_config import ExtractConfig
from ditto_core.extract_refine import core_pixels, gray_image, hand_slip, refine_options, refine_stop
from ditto_core.frames import FrameLoader
from ditto_core.recording import MaskKind, Recording
from ditto_core.rigid import refine_icp
from ditto_core.sampling import sample_frames, sample_frames_with_masks, tracking_mask
from ditto_core.tracking import depth_at, estimate_motion, fill_outside, lift_correspondences

__all__ = [
    "ExtractConfig",
    "Progress",
    "sample_frames",
    "lift_correspondences",
    "depth_at",
    "hand_position",
    "estimate_motion",
    "fill_outside",
    "extract_trajectory",
    "extraction_method",
    "refine_options",
    "refine_stop",
    "hand_slip",
]

Progress = Callable[[float, str], None]


def hand_position(
    hand_mask: np.ndarray, depth: np.ndarray, K: Intrinsics, *, max_window: int = 40
) -> tuple[np.ndarray | None, int]:
    """The hand position (3,) metres in the camera frame, and the window half-size used.

    The centre of the hand mask (mean pixel) is lifted with depth; while no valid depth lies in the square
    window around it, the window grows by one pixel (as in the paper's code). Only hand-mask pixels count, so
    a growing window does not pick up the object or the table. ``(None, -1)`` when none is found.
    """
    vs, us = np.nonzero(hand_mask)
    if vs.size == 0:
        return None, -1
    uc, vc = int(round(us.mean())), int(round(vs.mean()))
    h, w = depth.shape
    valid = np.isfinite(depth) & (depth > 0) & hand_mask
    for r in range(max_window + 1):
        v0, v1, u0, u1 = max(0, vc - r), min(h, vc + r + 1), max(0, uc - r), min(w, uc + r + 1)
        win = valid[v0:v1, u0:u1]
        if win.any():
            vv, uu = np.nonzero(win)
            uv = np.stack([uu + u0, vv + v0], axis=1)
            pts = lift_pixels(uv, depth[vv + v0, uu + u0], K)
            return np.nanmean(pts, axis=0), r
    return None, -1


def extraction_method(cfg: ExtractConfig) -> CorrespondenceMethod:
    """The correspondence method of ``cfg.method`` with ``cfg.method_options``; DIS also gets
    ``cfg.flow_coarse_above`` (unless the options set its ``coarse_above``)."""
    from ditto_core.correspondence import get_method, parse_spec

    opts = dict(cfg.method_options)
    if parse_spec(cfg.method)[0] == "dis":
        opts.setdefault("coarse_above", cfg.flow_coarse_above)
    return get_method(cfg.method, **opts)


def extract_trajectory(
    recording: Recording,
    config: ExtractConfig | None = None,
    *,
    bad_frames: Sequence[int] = (),
    progress: Progress | None = None,
    matcher: CorrespondenceMethod | None = None,
) -> TrajDocument:
    """Extract the object trajectory of a demonstration (paper Sec. III-A).

    Args:
        recording: the demonstration; needs object masks on the sampled frames (all but the last), and
            optionally a hand mask at the first sampled frame and a secondary mask at ``start_frame``.
        config: options (:class:`ExtractConfig`).
        bad_frames: frame indices to skip (the next good frame is used instead).
        progress: ``(fraction, stage)`` callback.
        matcher: a correspondence method instance to use instead of ``config.method`` (e.g. in tests).

    Returns:
        The TRAJ document (:class:`~ditto_core.documents.TrajDocument`).

    Raises:
        InvalidRecording: bad time steps, too few good frames, a missing or empty object mask.
        TrackingFailed: a step could not be estimated at all (with ``on_failure="raise"``).
    """
    cfg = config or ExtractConfig()
    t_begin = time.perf_counter()
    recording = recording.with_mask_cache()
    report = progress or (lambda f, s: None)
    report(0.0, "sampling frames")
    frames, warns = sample_frames_with_masks(recording, cfg.frames, bad_frames, cfg.min_object_pixels)
    method = matcher if matcher is not None else extraction_method(cfg)
    # regions of object and hand get the preset's full flow resolution (flow_coarse_above is for large objects;
    # another method than DIS is not built twice)
    coarse = matcher is None and cfg.flow_coarse_above is not None and getattr(method, "name", "") == "dis"
    hand_method = extraction_method(dataclasses.replace(cfg, flow_coarse_above=None)) if coarse else method
    method_name = getattr(method, "name", cfg.method) if matcher is not None else cfg.method
    K = recording.intrinsics
    # wall seconds per stage ("load": waiting for frames; "retrack": the part of the others spent on re-tracked
    # sub-steps)
    timings = {"load": 0.0, "correspondences": 0.0, "fit": 0.0, "refine": 0.0, "hand_gate": 0.0, "retrack": 0.0}

    # the sampled frames decoded ahead in a background thread (closed below; on an error, when collected)
    loader = FrameLoader(recording, frames)
    frame = loader.get

    # Object frame: origin at the object's point centroid at frames[0], camera orientation.
    rgb_a, depth_a = frame(frames[0])
    mask0 = recording.mask(MaskKind.OBJECT, frames[0])
    if (mask0 is None or not mask0.any()) and tracking_mask(recording, frames[0], cfg.min_object_pixels)[0] is None:
        mask0 = recording.require_mask(MaskKind.OBJECT, frames[0])  # raises, naming the missing mask
    pts0, _ = lift_depth(depth_a, K, mask0) if mask0 is not None else (np.zeros((0, 3)), None)
    if pts0.shape[0] < max(1, cfg.min_object_pixels):
        m_track, _ = tracking_mask(recording, frames[0], cfg.min_object_pixels)
        if m_track is not None:
            pts_t, _ = lift_depth(depth_a, K, m_track)
            if pts_t.shape[0] > pts0.shape[0]:
                warns.append(
                    f"the object is nearly hidden at frame {frames[0]}: the object frame's origin is the centroid "
                    "of the object and the hand holding it"
                )
                pts0 = pts_t
    if pts0.shape[0] == 0:
        raise InvalidRecording(f"{recording.source}: no valid depth inside the object mask of frame {frames[0]}")
    T0 = np.eye(4)
    T0[:3, 3] = pts0.mean(axis=0)

    motions: list[np.ndarray] = []
    steps: list[StepMetrics] = []
    poses = [T0]
    n_steps = len(frames) - 1
    proxied: set[int] = set()
    sparse: set[tuple[int, int, bool]] = set()  # (fa, fb, with_hand) steps under min_flow_coverage
    disputed: set[tuple[int, int, bool]] = set()  # steps whose refinement was rejected (guard or held-out check)

    def object_mask(i: int, with_hand: bool = False) -> np.ndarray | None:
        m, hand = tracking_mask(recording, i, cfg.min_object_pixels)
        if with_hand and not hand:
            h = recording.mask(MaskKind.HAND, i)
            if h is not None and h.any():
                m, hand = (h if m is None else (m | h)), True
        if hand:
            proxied.add(i)
        return m

    def pair_masks(fa: int, fb: int, with_hand: bool = False) -> tuple[np.ndarray | None, np.ndarray | None]:
        # both frames tracked the same way: the object alone, or the object with the hand holding it
        ha = tracking_mask(recording, fa, cfg.min_object_pixels)[1]
        hb = tracking_mask(recording, fb, cfg.min_object_pixels)[1]
        use = with_hand or ha or hb
        return object_mask(fa, use), object_mask(fb, use)

    def can_add_hand(fa: int, fb: int) -> bool:
        if cfg.min_object_pixels <= 0:
            return False
        ha, hb = recording.mask(MaskKind.HAND, fa), recording.mask(MaskKind.HAND, fb)
        return ha is not None and hb is not None and bool(ha.any()) and bool(hb.any())

    def direct(fa: int, fb: int, seed: int, with_hand: bool = False) -> tuple[np.ndarray, StepMetrics] | str:
        """One step estimated directly: (motion, metrics), or the reason it failed."""
        mask_a, mask_b = pair_masks(fa, fb, with_hand)
        if mask_a is None:
            return f"no object mask at frame {fa}"
        (ra, da), (rb, db) = frame(fa), frame(fb)
        mask_b = mask_b if cfg.mask_images else None
        hand_region = with_hand or any(tracking_mask(recording, f, cfg.min_object_pixels)[1] for f in (fa, fb))
        try:
            fit, n_corr, tt, _ = estimate_motion(
                hand_method if hand_region else method, ra, da, mask_a, rb, db, K, K,
                mask_b=mask_b,
                threshold=cfg.ransac_threshold,
                iterations=cfg.ransac_iterations,
                max_correspondences=cfg.max_correspondences,
                crop_margin=cfg.crop_margin,
                tight_margin=cfg.crop_margin_tight if cfg.crop_margin is not None else None,
                crop_target=cfg.crop_target,
                max_upscale=cfg.max_upscale,
                context_cap=cfg.crop_context_cap,
                seed=seed,
            )  # fmt: skip
        except TrackingFailed as exc:
            return str(exc)
        timings["correspondences"] += tt["correspondences"]
        timings["fit"] += tt["fit"]
        M = fit.T_b_a
        ratio = fit.num_inliers / max(1, n_corr)
        if n_corr < cfg.min_flow_coverage * int(mask_a.sum()):
            sparse.add((fa, fb, with_hand))
        weak = fit.num_inliers < cfg.min_inliers or ratio < cfg.min_inlier_ratio
        if cfg.refine and mask_b is not None and not weak:
            # weak estimates are re-tracked (subdivided, with the hand) and mostly replaced: not refined
            M = refined(M, ra, da, mask_a, rb, db, mask_b, seed, fa, fb, with_hand)
        if cfg.icp_refine:
            mb = pair_masks(fa, fb)[1]
            if mb is not None:
                src, _ = lift_depth(da, K, mask_a)
                dst, _ = lift_depth(db, K, mb)
                M = refine_icp(src, dst, M, max_distance=cfg.icp_max_distance).T_b_a
        return M, StepMetrics(
            correspondences=n_corr, inliers=fit.num_inliers, inlier_ratio=ratio, rmse=fit.rmse, weak=weak
        )

    def refined(
        M: np.ndarray, ra: np.ndarray, da: np.ndarray, ma: np.ndarray, rb: np.ndarray, db: np.ndarray,
        mb: np.ndarray, seed: int, fa: int, fb: int, with_hand: bool,
    ) -> np.ndarray:  # fmt: skip
        """The direct refinement of one step's motion, or M itself when the region is too small or it is rejected
        (then the step is disputed); a rejected refinement of the object alone is retried with the hand."""
        pts, _ = lift_depth(da, K, ma)
        if len(pts) == 0:
            return M
        hand = cfg.refine_with_hand and can_add_hand(fa, fb)
        ga, gb = gray_image(ra), gray_image(rb)

        def attempt(
            ma: np.ndarray, mb: np.ndarray, support: dict[str, Any] | None = None, *,
            check: tuple[np.ndarray, np.ndarray],
        ) -> np.ndarray | None:  # fmt: skip
            """The accepted refinement, M when the region is too small to refine, None when it is rejected."""
            t = time.perf_counter()
            opts = refine_options(cfg, int(np.count_nonzero(ma)))  # ma: the object's own mask (any hand: support)
            ref = refine_motion_direct(ga, da, ma, gb, db, mb, K, M, seed=seed, **(support or {}), **opts)
            timings["refine"] += time.perf_counter() - t
            if ref.pixels < cfg.refine_min_pixels or ref.used < cfg.refine_min_pixels // 2:
                return M
            dr, dt = motion_change(ref.T_b_a, M, pts.mean(axis=0))
            if dr > cfg.refine_max_rotation or dt > cfg.refine_max_translation:
                return None
            if cfg.refine_validate:
                ca, cb = check
                (c0, c1), _ = photometric_agreement(ga, da, ca, gb, cb, K, [M, ref.T_b_a], exclude=ref.sample)
                if not (1.0 - c1) <= cfg.refine_validate_slack * (1.0 - c0):  # held-out pixels agree less (or NaN)
                    return None
            return ref.T_b_a

        def hand_masks() -> tuple[np.ndarray, np.ndarray]:
            ha, hb = recording.mask(MaskKind.HAND, fa), recording.mask(MaskKind.HAND, fb)
            assert ha is not None and hb is not None
            return ha, hb

        def hand_region(ma: np.ndarray, mb: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
            """The object (masks in a and b) with the hand holding it at full weight: the hand's pixels join the
            point-to-plane term like the object's and the photometric term at ``cfg.refine_hand_photometric``
            (1: simply the object and hand masks' union)."""
            ha, hb = hand_masks()
            if cfg.refine_hand_photometric == 1.0:
                return ma | ha, mb | hb, {}
            sup = {"support_a": ha, "support_b": hb, "support_weight": 1.0}
            return ma, mb, {**sup, "support_photometric": cfg.refine_hand_photometric}

        check = (ma, mb)
        support: dict[str, Any] | None = None
        # the step was tracked on object and hand (pair_masks: asked for, or the object nearly hidden)
        tracked_with_hand = with_hand or any(tracking_mask(recording, f, cfg.min_object_pixels)[1] for f in (fa, fb))
        if tracked_with_hand and cfg.refine_hand_photometric != 1.0 and can_add_hand(fa, fb):
            # the hand's pixels become the full-weight support of the object's (photometric: refine_hand_photometric)
            ha, hb = hand_masks()
            if core_pixels(ma) < cfg.refine_min_pixels:
                return M
            ma, mb, support = hand_region(ma & ~ha, mb & ~hb)
            hand = False
        elif core_pixels(ma) < cfg.refine_min_pixels:
            if not hand:
                return M
            # too little of the object shows: refine on the object and the hand holding it (rigid in the grasp)
            ha, hb = hand_masks()
            check = (ma | ha, mb | hb)
            hand = False
            if core_pixels(check[0]) < cfg.refine_min_pixels:
                return M
            ma, mb, support = hand_region(ma, mb)
        elif hand and cfg.refine_hand_support > 0:
            # the hand holding the object joins with a small weight: it decides what the object's own pixels leave
            # unobserved (a plain ring's or a streaked roll's turn about its axis), hardly anything else
            ha, hb = hand_masks()
            support = {"support_a": ha, "support_b": hb, "support_weight": cfg.refine_hand_support}
        out = attempt(ma, mb, support, check=check)
        if support and hand and out is not None and out is not M and cfg.refine_hand_gate is not None:
            # the support assumes a rigid grasp: keep it only where the hand's own motion agrees with the result
            ha, hb = hand_masks()
            t = time.perf_counter()
            slip = hand_slip(ga, da, ha, gb, db, hb, K, out, seed, cfg)
            timings["hand_gate"] += time.perf_counter() - t
            if not slip <= cfg.refine_hand_gate:  # the hand moved otherwise (or showed too little to tell)
                out = attempt(ma, mb, check=(ma, mb))
                hand = False  # nor is it a rigid extension of the object for the fallback below
        if out is None and hand and cfg.refine_hand_fallback:
            # checked on the object's own pixels: the (textureless, maybe not rigid) hand must not dilute the check
            out = attempt(*hand_region(ma, mb), check=(ma, mb))
        if out is None:
            disputed.add((fa, fb, with_hand))
            return M
        return out

    def middle(fa: int, fb: int) -> int | None:
        """An intermediate frame with an object mask, as close to the middle as possible."""
        mid = (fa + fb) // 2
        for d in range(fb - fa):
            for g in (mid - d, mid + d):
                if fa < g < fb and g not in bad_set and object_mask(g) is not None:
                    return g
        return None

    def tracked(
        fa: int, fb: int, seed: int, depth: int, hand: bool, res: tuple[np.ndarray, StepMetrics] | str | None = None
    ) -> tuple[np.ndarray, StepMetrics] | str:
        """The step, re-estimated through intermediate frames when the direct estimate (``res``, computed when
        not given) fails or is weak."""
        if res is None:
            res = direct(fa, fb, seed, hand)
        thin = (fa, fb, hand) in sparse or (depth < cfg.retrack_disputed and (fa, fb, hand) in disputed)
        if not isinstance(res, str) and not res[1].weak and not thin:
            return res
        g = middle(fa, fb) if cfg.subdivide and depth < 6 else None
        if g is None:
            return res
        r1 = retrack(fa, g, seed + 1000 * (depth + 1), depth + 1, hand)
        r2 = retrack(g, fb, seed + 2000 * (depth + 1), depth + 1, hand) if not isinstance(r1, str) else r1
        if isinstance(r1, str) or isinstance(r2, str):
            return res
        (M1, s1), (M2, s2) = r1, r2
        sub = StepMetrics(
            correspondences=min(s1.correspondences, s2.correspondences),
            inliers=min(s1.inliers, s2.inliers),
            inlier_ratio=min(s1.inlier_ratio, s2.inlier_ratio),
            rmse=max(s1.rmse, s2.rmse),
            weak=s1.weak or s2.weak,
            via=[*s1.via, g, *s2.via],
        )
        if isinstance(res, str) or not sub.weak or (res[1].weak and sub.inlier_ratio > res[1].inlier_ratio):
            return M2 @ M1, sub
        return res

    nested = [0]

    def retrack(fa: int, fb: int, seed: int, depth: int, hand: bool) -> tuple[np.ndarray, StepMetrics] | str:
        """:func:`tracked` beyond a step's direct estimate (through intermediate frames, or with the hand), its
        time counted in ``timings["retrack"]`` (once, however deeply nested)."""
        t = time.perf_counter()
        nested[0] += 1
        try:
            return tracked(fa, fb, seed, depth, hand)
        finally:
            nested[0] -= 1
            if nested[0] == 0:
                timings["retrack"] += time.perf_counter() - t

    def stays_weak(fa: int, fb: int) -> bool:
        """Whether tracking the object alone from fa to fb is weak through any intermediate frames: it shows
        fewer than ``min_inliers`` pixels at fa (every chain's first step starts there: inliers <= pixels)
        and no frame of [fa, fb] is tracked with the hand (which would add the hand's pixels)."""
        m, hand = tracking_mask(recording, fa, cfg.min_object_pixels)
        if hand or m is None or int(m.sum()) >= cfg.min_inliers:
            return False
        return not any(
            g not in bad_set and tracking_mask(recording, g, cfg.min_object_pixels)[1] for g in range(fa + 1, fb + 1)
        )

    def step(fa: int, fb: int, seed: int) -> tuple[np.ndarray, StepMetrics] | str:
        before = set(proxied)
        res0 = direct(fa, fb, seed, False)
        res_h: tuple[np.ndarray, StepMetrics] | str | None = None
        hand_frames: set[int] = set()
        if (isinstance(res0, str) or res0[1].weak) and can_add_hand(fa, fb) and stays_weak(fa, fb):
            # The object alone cannot give a good step (too few pixels): track with the hand first and skip the
            # object-only re-tracking when that is good (the result that the order below would adopt anyway).
            start = set(proxied)
            res_h = retrack(fa, fb, seed, 0, True)
            if not isinstance(res_h, str) and not res_h[1].weak:
                return res_h
            hand_frames = proxied - start
            proxied.intersection_update(start)
        res = tracked(fa, fb, seed, 0, False, res0)
        if (isinstance(res, str) or res[1].weak) and can_add_hand(fa, fb):
            # a small or mostly hidden object: track it together with the hand holding it
            kept = set(proxied)
            if res_h is None:
                res_h = retrack(fa, fb, seed, 0, True)
            proxied.update(hand_frames)
            better = not isinstance(res_h, str) and (
                isinstance(res, str) or not res_h[1].weak or res_h[1].inliers > res[1].inliers
            )
            if better:
                return res_h
            proxied.intersection_update(kept)
        elif isinstance(res, str):
            proxied.intersection_update(before)
        return res

    bad_set = {int(b) for b in bad_frames}
    for k in range(n_steps):
        fa, fb = frames[k], frames[k + 1]
        report(0.05 + 0.9 * k / n_steps, f"step {k + 1}/{n_steps}: frames {fa} -> {fb}")
        if object_mask(fa) is None:
            recording.require_mask(MaskKind.OBJECT, fa)
        res = step(fa, fb, cfg.seed + k)
        if isinstance(res, str):
            msg = f"step {k} (frames {fa} -> {fb}): {res}"
            hint = (
                "the object may be hidden or moving too fast there; check its masks on these frames, "
                f"or mark frame {fb} bad to skip it"
            )
            if cfg.on_failure == "raise":
                raise TrackingFailed(f"{recording.source}: {msg}; {hint}")
            warns.append(f"{msg}; motion set to identity and flagged weak (on_failure='identity')")
            M = np.eye(4)
            motions.append(M)
            steps.append(StepMetrics(correspondences=0, inliers=0, inlier_ratio=0.0, rmse=0.0, weak=True))
            poses.append(M @ poses[-1])
            continue
        M, st = res
        if st.via:
            warns.append(f"step {k} (frames {fa} -> {fb}) was tracked through frames {st.via}")
        if st.weak:
            warns.append(
                f"step {k} (frames {fa} -> {fb}) is weak: {st.inliers} inliers of {st.correspondences} "
                f"(ratio {st.inlier_ratio:.2f}; minimum {cfg.min_inliers} and {cfg.min_inlier_ratio:.2f}); "
                f"check the object masks there or mark frame {fb} bad"
            )
        motions.append(M)
        steps.append(st)
        poses.append(M @ poses[-1])

    if proxied:
        warns.append(
            f"the object shows fewer than {cfg.min_object_pixels} pixels at frames {sorted(proxied)} (hidden by the "
            "hand?): tracked together with the hand holding it there"
        )

    loader.close()
    timings["load"] = loader.wait_s

    # Hand position at t_start (the first sampled frame), in the object frame.
    report(0.96, "hand position")
    hand_in_object: list[float] | None = None
    hand_frame: int | None = None
    hand_mask = recording.mask(MaskKind.HAND, frames[0])
    if hand_mask is None or not hand_mask.any():
        warns.append(f"no hand mask at frame {frames[0]}: hand position unknown")
    else:
        p, _ = hand_position(hand_mask, depth_a, K, max_window=cfg.hand_max_window)
        if p is None:
            warns.append(f"no valid depth near the hand-mask centre at frame {frames[0]}: hand position unknown")
        else:
            hand_in_object = [float(x) for x in (p - T0[:3, 3])]
            hand_frame = frames[0]

    sec = recording.mask(MaskKind.SECONDARY, cfg.start_frame) if cfg.start_frame < recording.num_frames else None
    has_secondary = sec is not None and bool(sec.any())
    start_obj = recording.mask(MaskKind.OBJECT, cfg.start_frame) if cfg.start_frame < recording.num_frames else None
    if start_obj is None or not start_obj.any():
        warns.append(f"no object mask at the start frame {cfg.start_frame}: warping will need one")
    timings["total"] = time.perf_counter() - t_begin
    report(1.0, "done")
    return TrajDocument(
        episode=recording.source,
        frames=frames,
        start_frame=cfg.start_frame,
        T_cam_object=[as_nested(T) for T in poses],
        motions=[as_nested(M) for M in motions],
        hand_in_object=hand_in_object,
        hand_frame=hand_frame,
        has_secondary=has_secondary,
        inliers=[s.inliers for s in steps],
        inlier_ratio=[s.inlier_ratio for s in steps],
        rmse=[s.rmse for s in steps],
        steps=steps,
        method=method_name,
        config=cfg.to_dict(),
        intrinsics=IntrinsicsDoc(**K.to_dict()),  # type: ignore[arg-type]
        bad_frames=sorted({int(b) for b in bad_frames}),
        warnings=warns,
        timings=timings,
    )
