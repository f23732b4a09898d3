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

import numpy as np

from ditto_core.correspondence.base import CorrespondenceMethod
from ditto_core.documents import IntrinsicsDoc, StepMetrics, TrajDocument, as_nested
from ditto_core.errors import TrackingFailed
from ditto_core.extract_config import ExtractConfig
from ditto_core.extract_origin import hand_in_object, hand_position, object_origin
from ditto_core.extract_refine import hand_slip, refine_options, refine_stop
from ditto_core.extract_steps import StepTracker, Tracked
from ditto_core.frames import FrameLoader
from ditto_core.recording import MaskKind, Recording
from ditto_core.sampling import sample_frames, sample_frames_with_masks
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
    _, depth_a = loader.get(frames[0])
    T0 = object_origin(recording, frames[0], depth_a, cfg.min_object_pixels, warns)
    tracker = StepTracker(recording, cfg, method, hand_method, loader.get, timings, bad_frames)
    motions, steps = track_steps(tracker, frames, warns, report)
    poses = chain_motions(T0, motions)
    loader.close()
    timings["load"] = loader.wait_s

    report(0.96, "hand position")
    hand, hand_frame = hand_in_object(recording, frames[0], depth_a, T0, cfg.hand_max_window, warns)
    has_secondary = start_frame_checks(recording, cfg.start_frame, warns)
    timings["total"] = time.perf_counter() - t_begin
    report(1.0, "done")
    return TrajDocument(
        episode=recording.source,
        frames=frames,
        start_frame=cfg.start_frame,
        T_cam_object=[as_nested(T) for T in poses],
        motions=[as_nested(M) for M in motions],
        hand_in_object=hand,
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


def track_steps(
    tracker: StepTracker, frames: Sequence[int], warnings: list[str], report: Progress
) -> tuple[list[np.ndarray], list[StepMetrics]]:
    """The motions (4, 4) of every step ``frames[k] -> frames[k+1]`` and their metrics (each through
    :func:`accept_step`), with a warning appended to ``warnings`` that names the frames tracked together with
    the hand.

    Raises:
        InvalidRecording: a step's first frame has no object mask.
        TrackingFailed: a step could not be estimated at all (with ``on_failure="raise"``).
    """
    cfg, recording = tracker.cfg, tracker.recording
    motions: list[np.ndarray] = []
    steps: list[StepMetrics] = []
    proxied: set[int] = set()
    n_steps = len(frames) - 1
    for k in range(n_steps):
        fa, fb = frames[k], frames[k + 1]
        report(0.05 + 0.9 * k / n_steps, f"step {k + 1}/{n_steps}: frames {fa} -> {fb}")
        mask, hand = tracker.object_mask(fa)
        if hand:
            proxied.add(fa)
        if mask is None:
            recording.require_mask(MaskKind.OBJECT, fa)
        res = tracker.step(fa, fb, cfg.seed + k)
        proxied |= res.proxied
        M, st = accept_step(res, k, fa, fb, cfg, recording.source, warnings)
        motions.append(M)
        steps.append(st)
    if proxied:
        warnings.append(
            f"the object shows fewer than {cfg.min_object_pixels} pixels at frames {sorted(proxied)} (hidden by the "
            "hand?): tracked together with the hand holding it there"
        )
    return motions, steps


def accept_step(
    res: Tracked, k: int, fa: int, fb: int, cfg: ExtractConfig, source: str | None, warnings: list[str]
) -> tuple[np.ndarray, StepMetrics]:
    """The per-step quality gate: step ``k``'s (frames ``fa -> fb``) motion (4, 4) and metrics, with a warning
    appended to ``warnings`` when it was tracked through intermediate frames or is weak; a failed step raises,
    or with ``cfg.on_failure="identity"`` becomes the identity, flagged weak.

    Raises:
        TrackingFailed: the step failed (with ``on_failure="raise"``).
    """
    if isinstance(res.estimate, str):
        msg = f"step {k} (frames {fa} -> {fb}): {res.estimate}"
        hint = (
            "the object may be hidden or moving too fast there; check its masks on these frames, "
            f"or mark frame {fb} bad to skip it"
        )
        if cfg.on_failure == "raise":
            raise TrackingFailed(f"{source}: {msg}; {hint}")
        warnings.append(f"{msg}; motion set to identity and flagged weak (on_failure='identity')")
        return np.eye(4), StepMetrics(correspondences=0, inliers=0, inlier_ratio=0.0, rmse=0.0, weak=True)
    M, st = res.estimate
    if st.via:
        warnings.append(f"step {k} (frames {fa} -> {fb}) was tracked through frames {st.via}")
    if st.weak:
        contradicted = cfg.max_free_space_violation is not None and st.free_space > cfg.max_free_space_violation
        why = (
            f"it moves {st.free_space:.0%} of the object's points in front of surfaces frame {fb} sees behind them "
            f"(at most {cfg.max_free_space_violation:.0%})"
            if contradicted
            else f"{st.inliers} inliers of {st.correspondences} (ratio {st.inlier_ratio:.2f}; "
            f"minimum {cfg.min_inliers} and {cfg.min_inlier_ratio:.2f})"
        )
        warnings.append(
            f"step {k} (frames {fa} -> {fb}) is weak: {why}; check the object masks there or mark frame {fb} bad"
        )
    return M, st


def chain_motions(T0: np.ndarray, motions: Sequence[np.ndarray]) -> list[np.ndarray]:
    """``T_cam_object`` (4, 4) at every sampled frame: ``T0`` chained with the relative motions,
    ``T_cam_object[t+1] = motions[t] @ T_cam_object[t]`` (docs/conventions.md)."""
    poses = [T0]
    for M in motions:
        poses.append(M @ poses[-1])
    return poses


def start_frame_checks(recording: Recording, start_frame: int, warnings: list[str]) -> bool:
    """Whether the start frame (the hand-free image warping uses) has a secondary-object mask; a warning appended
    to ``warnings`` when it has no object mask."""
    inside = start_frame < recording.num_frames
    sec = recording.mask(MaskKind.SECONDARY, start_frame) if inside else None
    start_obj = recording.mask(MaskKind.OBJECT, start_frame) if inside else None
    if start_obj is None or not start_obj.any():
        warnings.append(f"no object mask at the start frame {start_frame}: warping will need one")
    return sec is not None and bool(sec.any())
