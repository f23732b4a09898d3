"""Transferring a demonstration trajectory to a live observation (paper Sec. III-B).

The demo->live rigid transforms of the manipulated object (``T_live_demo_object``) and, when present, the
secondary object (``T_live_demo_secondary``) come from correspondences between the demo's hand-free start
image (inside the object's / secondary's mask) and the live image, by default XFeat (LoFTR's role in the
paper; optionally with re-detection), lifted with both depth images and fit by RANSAC + SVD. The warped
trajectories are ``T_rel @ T_cam_object[t]`` (paper Eq. 1-2); with a secondary object they are blended with
the mixing weights of :mod:`ditto_core.mixing` (object-anchored at the start, secondary-anchored at the end).
The hand position is carried along with the object: ``hand_cam = T_live_demo_object @ T_cam_object[0] @ h``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ditto_core.correspondence.base import CorrespondenceMethod
from ditto_core.documents import IntrinsicsDoc, TrajDocument, WarpedDocument, as_nested
from ditto_core.errors import InvalidConfig, InvalidRecording, TrackingFailed, WarpFailed
from ditto_core.mixing import MIXING_NAMES, blend_poses, mixing_weights
from ditto_core.recording import MaskKind, Recording
from ditto_core.rigid import RigidFit, refine_icp
from ditto_core.trajectory import Progress, estimate_motion

__all__ = ["WarpConfig", "method_spec", "matcher_options", "estimate_demo_to_live", "warp_trajectory"]


@dataclass(frozen=True)
class WarpConfig:
    """Options of :func:`warp_trajectory`."""

    # Correspondence method between the demo start image and the live image (a global matcher: strong
    # rotations, little occlusion, precision over recall). "xfeat" plays LoFTR's role in the paper.
    method: str = "xfeat"
    # Re-detect the object first and match on crops (the paper's "Detection" column, CNOS-like).
    detect: bool = False
    method_options: Mapping[str, Any] = field(default_factory=dict)
    # "gaussian" (paper: alpha(t) = G(t | 0, sigma (T-1)), alpha(0) = 1) or "normalized" (official code).
    mixing: str = "gaussian"
    sigma: float = 0.5
    scale: float = 5.0
    # RANSAC inlier threshold (metres) and most hypotheses; a global matcher has more outliers than flow.
    ransac_threshold: float = 0.005
    ransac_iterations: int = 2000
    # Fewer inliers than this fails the transfer (WarpFailed) rather than returning a guess: with a 40 deg turn
    # XFeat keeps ~7 inliers on the synthetic box, and such fits were 0.014 rad off in one scene, 0.1 rad in another.
    min_inliers: int = 12
    # Fewer inliers than this adds a warning to the WARPED document (the transfer may be inaccurate).
    warn_inliers: int = 20
    # Optional point-to-point ICP (open3d) of the demo object's cloud onto the live cloud near it.
    icp_refine: bool = False
    icp_max_distance: float = 0.01
    # With an XFeat method and no explicit ``rotations`` option: match without the rotation search first and
    # run the full search only when that gives fewer than warn_inliers inliers (most live scenes turn the
    # object by less than ~20 deg, where one pass suffices).
    cheap_first: bool = True
    # torch intra-op threads for a learned matcher (XFeat, LightGlue, LoFTR) unless method_options sets
    # num_threads; None keeps the method's default. One thread: on this 2-core machine shared with other jobs
    # the synthetic warp took 0.64 s (median of 5) with 1 thread and 13 s with 2 (OpenMP spin-waiting).
    num_threads: int | None = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mixing not in MIXING_NAMES:
            raise InvalidConfig(f"unknown mixing {self.mixing!r}; valid options are {', '.join(MIXING_NAMES)}")
        if not self.ransac_threshold > 0:
            raise InvalidConfig(f"ransac_threshold must be > 0 metres, got {self.ransac_threshold!r}")

    def to_dict(self) -> dict[str, object]:
        d = dataclasses.asdict(self)
        d["method_options"] = dict(self.method_options)
        return d


def method_spec(method: str, detect: bool) -> str:
    """The correspondence spec string: ``"xfeat"`` + detect -> ``"xfeat+detect"``."""
    m = method.strip().lower()
    return m if (not detect or m.endswith("+detect")) else m + "+detect"


def matcher_options(config: WarpConfig) -> dict[str, Any]:
    """The options the warp builds its matcher with: ``method_options`` plus ``num_threads`` where the method
    has that option and it is not set."""
    opts = dict(config.method_options)
    if config.num_threads is not None and "num_threads" not in opts:
        from ditto_core.correspondence.registry import method_options
        from ditto_core.errors import DittoError

        try:
            names = method_options(method_spec(config.method, config.detect))
        except DittoError:
            names = ()
        if "num_threads" in names:
            opts["num_threads"] = int(config.num_threads)
    return opts


def estimate_demo_to_live(
    method: CorrespondenceMethod,
    demo: Recording,
    demo_frame: int,
    kind: MaskKind,
    live: Recording,
    live_frame: int,
    config: WarpConfig,
    *,
    seed: int = 0,
) -> tuple[RigidFit, int, list[int] | None, float]:
    """``T_live_demo`` of one object from the demo frame's ``kind`` mask to the live frame.

    Returns:
        (fit with ``T_b_a`` = ``T_live_demo``, lifted pairs, live box [x0, y0, x1, y1] around the inlier matches,
        seconds).

    Raises:
        InvalidRecording: no (or an empty) ``kind`` mask on the demo frame.
        WarpFailed: too few correspondences or inliers.
    """
    t0 = time.perf_counter()
    mask = demo.require_mask(kind, demo_frame)
    try:
        fit, n, _, inlier_uv = estimate_motion(
            method,
            demo.rgb(demo_frame),
            demo.depth(demo_frame),
            mask,
            live.rgb(live_frame),
            live.depth(live_frame),
            demo.intrinsics,
            live.intrinsics,
            threshold=config.ransac_threshold,
            iterations=config.ransac_iterations,
            max_correspondences=None,
            crop_margin=None,
            seed=seed,
        )
    except TrackingFailed as exc:
        raise WarpFailed(f"{kind.value}: demo frame {demo_frame} -> live frame {live_frame}: {exc}") from exc
    if fit.num_inliers < config.min_inliers:
        raise WarpFailed(
            f"{kind.value}: demo frame {demo_frame} -> live frame {live_frame}: only {fit.num_inliers} inliers of "
            f"{n} correspondences (minimum {config.min_inliers}); is the {kind.value} visible in the live image? "
            "Try another method or --detect"
        )
    if config.icp_refine:
        from ditto_core.camera import lift_depth

        src, _ = lift_depth(demo.depth(demo_frame), demo.intrinsics, mask)
        dst, _ = lift_depth(live.depth(live_frame), live.intrinsics)
        fit = refine_icp(src, dst, fit.T_b_a, max_distance=config.icp_max_distance)
    box = None
    if inlier_uv.shape[0]:
        x0, y0 = np.floor(inlier_uv.min(axis=0)).astype(int)
        x1, y1 = np.ceil(inlier_uv.max(axis=0)).astype(int)
        box = [int(x0), int(y0), int(x1), int(y1)]
    return fit, n, box, time.perf_counter() - t0


def _unrotated(matcher: CorrespondenceMethod) -> CorrespondenceMethod | None:
    """The same matcher without its in-plane rotation search (XFeat's ``rotations=1``), or None when it has no
    rotation search left to skip (another method, ``rotations`` set explicitly, a ``+detect`` wrapper)."""
    conf = getattr(matcher, "config", None)
    if conf is None or not dataclasses.is_dataclass(conf) or isinstance(conf, type):
        return None
    if "rotations" not in {f.name for f in dataclasses.fields(conf)} or getattr(conf, "rotations", 0) is not None:
        return None
    try:
        return type(matcher)(dataclasses.replace(conf, rotations=1))  # type: ignore[call-arg]
    except TypeError:
        return None


def _match_report(fit: RigidFit, n: int) -> dict[str, float]:
    return {
        "correspondences": float(n),
        "inliers": float(fit.num_inliers),
        "inlier_ratio": fit.num_inliers / max(1, n),
        "rmse": float(fit.rmse),
    }


def warp_trajectory(
    traj: TrajDocument,
    demo: Recording,
    live: Recording,
    config: WarpConfig | None = None,
    *,
    live_frame: int = 0,
    progress: Progress | None = None,
    matcher: CorrespondenceMethod | None = None,
) -> WarpedDocument:
    """Warp a TRAJ onto a live observation (paper Sec. III-B).

    Args:
        traj: the extracted demonstration trajectory.
        demo: the demonstration recording (its ``traj.start_frame`` image, depth and object/secondary masks).
        live: the live recording (any layout; one frame suffices).
        config: options (:class:`WarpConfig`).
        live_frame: which live frame to use.
        progress: ``(fraction, stage)`` callback.
        matcher: a correspondence method instance to use instead of ``config.method`` (e.g. in tests).

    Returns:
        The WARPED document: live-camera poses ``T_cam_object`` (T, 4, 4) with TRAJ's object-frame convention.

    Raises:
        InvalidRecording: a needed mask is missing; WarpFailed: a demo->live transform could not be estimated.
    """
    cfg = config or WarpConfig()
    t_begin = time.perf_counter()
    report = progress or (lambda f, s: None)
    if not 0 <= live_frame < live.num_frames:
        raise InvalidRecording(f"{live.source}: live frame {live_frame} out of range 0..{live.num_frames - 1}")
    spec = method_spec(cfg.method, cfg.detect)
    if matcher is None:
        from ditto_core.correspondence import get_method

        report(0.0, f"loading {spec}")
        matcher = get_method(spec, **matcher_options(cfg))
        method_name = spec
    else:
        method_name = getattr(matcher, "name", spec)
    timings: dict[str, float] = {"setup": time.perf_counter() - t_begin}
    warns: list[str] = []
    start = traj.start_frame

    # XFeat's in-plane rotation search costs up to 8 descriptor passes per object: try the unrotated pass
    # first and fall back to the full search only when it gives fewer than warn_inliers inliers.
    cheap = _unrotated(matcher) if cfg.cheap_first else None

    def match(kind: MaskKind, seed: int) -> tuple[RigidFit, int, list[int] | None, float]:
        assert matcher is not None
        if cheap is not None:
            try:
                res = estimate_demo_to_live(cheap, demo, start, kind, live, live_frame, cfg, seed=seed)
                if res[0].num_inliers >= cfg.warn_inliers:
                    return res
            except WarpFailed:
                pass
        return estimate_demo_to_live(matcher, demo, start, kind, live, live_frame, cfg, seed=seed)

    report(0.1, "matching the object")
    fit_o, n_o, box_o, dt = match(MaskKind.OBJECT, cfg.seed)
    timings["object_match"] = dt
    T_lo = fit_o.T_b_a
    if fit_o.num_inliers < cfg.warn_inliers:
        warns.append(f"object: only {fit_o.num_inliers} inliers of {n_o} matches; the transfer may be inaccurate")

    fit_s: RigidFit | None = None
    n_s = 0
    if traj.has_secondary:
        report(0.5, "matching the secondary object")
        fit_s, n_s, _, dt = match(MaskKind.SECONDARY, cfg.seed + 1)
        timings["secondary_match"] = dt
        if fit_s.num_inliers < cfg.warn_inliers:
            warns.append(
                f"secondary: only {fit_s.num_inliers} inliers of {n_s} matches; the transfer may be inaccurate"
            )

    report(0.9, "warping")
    t0 = time.perf_counter()
    poses = traj.poses()
    anchored_o = np.einsum("ij,tjk->tik", T_lo, poses)
    T = poses.shape[0]
    if fit_s is not None:
        anchored_s = np.einsum("ij,tjk->tik", fit_s.T_b_a, poses)
        alpha = mixing_weights(T, cfg.mixing, sigma=cfg.sigma, scale=cfg.scale)
        final = blend_poses(anchored_o, anchored_s, alpha)
    else:
        anchored_s = None
        alpha = np.ones(T)
        final = anchored_o
    hand_cam = None
    if traj.hand_in_object is not None:
        h = np.append(np.asarray(traj.hand_in_object, dtype=np.float64), 1.0)
        hand_cam = [float(x) for x in (T_lo @ poses[0] @ h)[:3]]
    timings["warp"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_begin
    report(1.0, "done")
    return WarpedDocument(
        traj_episode=traj.episode,
        live=live.source,
        frames=list(traj.frames),
        T_cam_object=[as_nested(P) for P in final],
        T_cam_object_object_anchored=[as_nested(P) for P in anchored_o],
        T_cam_object_secondary_anchored=None if anchored_s is None else [as_nested(P) for P in anchored_s],
        T_live_demo_object=as_nested(T_lo),
        T_live_demo_secondary=None if fit_s is None else as_nested(fit_s.T_b_a),
        alpha=[float(a) for a in alpha],
        mixing=cfg.mixing if fit_s is not None else "none",
        hand_cam=hand_cam,
        method=method_name,
        detect=cfg.detect or method_name.endswith("+detect"),
        object_match=_match_report(fit_o, n_o),
        secondary_match=None if fit_s is None else _match_report(fit_s, n_s),
        object_box_live=box_o,
        intrinsics=IntrinsicsDoc(**live.intrinsics.to_dict()),  # type: ignore[arg-type]
        warnings=warns,
        timings=timings,
    )
