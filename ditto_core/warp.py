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
from typing import Any, Literal

import numpy as np

from ditto_core.correspondence.base import CorrespondenceMethod
from ditto_core.documents import IntrinsicsDoc, TrajDocument, WarpedDocument, as_nested
from ditto_core.errors import InvalidConfig, InvalidRecording, TrackingFailed, WarpFailed
from ditto_core.mixing import MIXING_NAMES, blend_poses, mixing_weights
from ditto_core.recording import MaskKind, Recording
from ditto_core.registration import (
    Registration,
    RegistrationConfig,
    TableView,
    prepare_demo_view,
    prepare_view,
    register_on_table,
    score_transform,
)
from ditto_core.rigid import RigidFit, fit_rigid_ransac, refine_icp
from ditto_core.trajectory import Progress, lift_correspondences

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
    # "normalized" (the official code, default) or "gaussian" (the paper's text: alpha(t) = G(t | 0, sigma (T-1)),
    # alpha(0) = 1). The Gaussian ends at alpha = e^-2 = 0.135, so 13.5 % of the distance between the object's live
    # start and the container stays in the last pose: with the true demo->live transforms the warped end pose was
    # 20-42 mm off on the benchmark (docs/benchmark.md) against 0.9-1.5 mm with "normalized".
    mixing: str = "normalized"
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
    # Tabletop registration (ditto_core.registration) when the matcher is not convincing: "fallback" (default)
    # keeps the matcher's fit when it has >= warn_inliers inliers and the registration's geometric check
    # accepts it, otherwise registers the object on the table (seeded with the matcher's fit) and takes the
    # better-scoring accepted transform; "always" runs the registration every time; "off" is matcher only.
    registration: Literal["off", "fallback", "always"] = "fallback"
    registration_config: RegistrationConfig = field(default_factory=RegistrationConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mixing not in MIXING_NAMES:
            raise InvalidConfig(f"unknown mixing {self.mixing!r}; valid options are {', '.join(MIXING_NAMES)}")
        if self.registration not in ("off", "fallback", "always"):
            raise InvalidConfig(f"unknown registration {self.registration!r}; valid options are off, fallback, always")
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


@dataclass(frozen=True)
class _Match:
    """One matcher attempt: the RANSAC fit (None when it failed), lifted pairs (demo camera, live camera),
    the live box around the inliers, seconds, and why it is not usable (empty when it is)."""

    fit: RigidFit | None
    n: int
    pairs: tuple[np.ndarray, np.ndarray] | None
    box: list[int] | None
    seconds: float
    problem: str


def _match(
    method: CorrespondenceMethod,
    demo: Recording,
    demo_frame: int,
    kind: MaskKind,
    live: Recording,
    live_frame: int,
    config: WarpConfig,
    *,
    seed: int = 0,
) -> _Match:
    t0 = time.perf_counter()
    mask = demo.require_mask(kind, demo_frame)
    where = f"{kind.value}: demo frame {demo_frame} -> live frame {live_frame}"
    corr = method(demo.rgb(demo_frame), live.rgb(live_frame), mask)
    pa, pb = lift_correspondences(
        corr, demo.depth(demo_frame), live.depth(live_frame), demo.intrinsics, live.intrinsics
    )
    ok = np.isfinite(pa[:, 0])
    pa, pb, uv_b = pa[ok], pb[ok], corr.points_b[ok]
    n = int(pa.shape[0])
    if n < 3:
        msg = f"{where}: only {n} correspondences with valid depth on both sides ({len(corr)} matched)"
        return _Match(None, n, (pa, pb), None, time.perf_counter() - t0, msg)
    try:
        fit = fit_rigid_ransac(
            pa, pb, threshold=config.ransac_threshold, max_iterations=config.ransac_iterations, seed=seed
        )
    except TrackingFailed as exc:
        return _Match(None, n, (pa, pb), None, time.perf_counter() - t0, f"{where}: {exc}")
    problem = ""
    if fit.num_inliers < config.min_inliers:
        problem = (
            f"{where}: only {fit.num_inliers} inliers of {n} correspondences (minimum {config.min_inliers}); "
            f"is the {kind.value} visible in the live image? Try another method or --detect"
        )
    elif config.icp_refine:
        from ditto_core.camera import lift_depth

        src, _ = lift_depth(demo.depth(demo_frame), demo.intrinsics, mask)
        dst, _ = lift_depth(live.depth(live_frame), live.intrinsics)
        fit = refine_icp(src, dst, fit.T_b_a, max_distance=config.icp_max_distance)
    box = None
    inlier_uv = uv_b[fit.inliers[: uv_b.shape[0]]] if fit.inliers.shape[0] == uv_b.shape[0] else uv_b[:0]
    if inlier_uv.shape[0]:
        x0, y0 = np.floor(inlier_uv.min(axis=0)).astype(int)
        x1, y1 = np.ceil(inlier_uv.max(axis=0)).astype(int)
        box = [int(x0), int(y0), int(x1), int(y1)]
    return _Match(fit, n, (pa, pb), box, time.perf_counter() - t0, problem)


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
    """``T_live_demo`` of one object from the demo frame's ``kind`` mask to the live frame, by the matcher
    alone (RANSAC + SVD on the lifted matches; :func:`warp_trajectory` adds the tabletop registration).

    Returns:
        (fit with ``T_b_a`` = ``T_live_demo``, lifted pairs, live box [x0, y0, x1, y1] around the inlier matches,
        seconds).

    Raises:
        InvalidRecording: no (or an empty) ``kind`` mask on the demo frame.
        WarpFailed: too few correspondences or inliers.
    """
    m = _match(method, demo, demo_frame, kind, live, live_frame, config, seed=seed)
    if m.fit is None or m.problem:
        raise WarpFailed(m.problem)
    return m.fit, m.n, m.box, m.seconds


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


def _match_report(
    fit: RigidFit, n: int, reg: Registration | None = None, matcher: RigidFit | None = None
) -> dict[str, float]:
    out = {
        "correspondences": float(n),
        "inliers": float(fit.num_inliers),
        "inlier_ratio": fit.num_inliers / max(1, n),
        "rmse": float(fit.rmse),
    }
    if matcher is not None and matcher is not fit:
        out["matcher_inliers"] = float(matcher.num_inliers)
    if reg is not None:
        out.update(
            confidence=reg.confidence, fitness=reg.fitness, violation=reg.violation, coverage=reg.coverage,
            photometric=reg.photometric, feature_agreement=float(reg.features), score=reg.score, margin=reg.margin,
            ambiguous=float(reg.ambiguous), hypotheses=float(reg.hypotheses), registration_s=reg.seconds,
        )  # fmt: skip
    return out


def _describe(reg: Registration | None) -> str:
    if reg is None:
        return "the tabletop registration found no candidate on the live table"
    return (
        f"the tabletop registration is not convincing (fitness {reg.fitness:.2f}, free-space violation "
        f"{reg.violation:.2f}, coverage {reg.coverage:.2f}, photometric {reg.photometric:.2f})"
    )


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

    views: dict[str, TableView] = {}
    view_problem: list[str] = []

    def table_views() -> tuple[TableView, TableView] | None:
        """The demo start image and the live image prepared for registration (once per warp)."""
        if not views and not view_problem:
            from ditto_core.errors import DittoError

            t0 = time.perf_counter()
            try:
                # the demo side is the same for every live view: prepared once per demo (content-keyed)
                views["demo"] = prepare_demo_view(
                    demo.rgb(start), demo.depth(start), demo.intrinsics, config=cfg.registration_config
                )
                views["live"] = prepare_view(
                    live.rgb(live_frame), live.depth(live_frame), live.intrinsics, segments=True,
                    config=cfg.registration_config,
                )  # fmt: skip
            except DittoError as exc:
                view_problem.append(f"no table plane for the registration: {exc}")
            timings["registration_setup"] = time.perf_counter() - t0
        return (views["demo"], views["live"]) if views else None

    Result = tuple[RigidFit, int, list[int] | None, dict[str, float], str]

    def transfer(kind: MaskKind, seed: int) -> Result:
        """(fit, correspondences, live box, match report, source) of one object; raises WarpFailed.

        With a cheap matcher (XFeat without its rotation search) it runs first; the full matcher runs only
        when neither the cheap matches nor the registration seeded with them are convincing."""
        assert matcher is not None
        t0 = time.perf_counter()
        attempts = [cheap, matcher] if cheap is not None else [matcher]
        for i, method in enumerate(attempts):
            m = _match(method, demo, start, kind, live, live_frame, cfg, seed=seed)
            try:
                return resolve(kind, m, final=i == len(attempts) - 1)
            except WarpFailed:
                if i == len(attempts) - 1:
                    raise
            finally:
                timings[f"{kind.value}_match"] = time.perf_counter() - t0
        raise AssertionError("unreachable")

    def resolve(kind: MaskKind, m: _Match, *, final: bool) -> Result:
        """Decide between the matcher's fit and the tabletop registration (WarpFailed: neither convinces)."""
        usable = m.fit is not None and not m.problem
        if cfg.registration == "off":
            if not final and (m.fit is None or m.problem or m.fit.num_inliers < cfg.warn_inliers):
                raise WarpFailed(m.problem or "weak")  # try the full matcher
            if m.fit is None or m.problem:
                raise WarpFailed(m.problem)
            return m.fit, m.n, m.box, _match_report(m.fit, m.n), "matcher"
        t0 = time.perf_counter()
        tv = table_views()
        mask = demo.require_mask(kind, start)
        check: Registration | None = None
        reg: Registration | None = None
        if tv is not None and usable and m.fit is not None:
            check = score_transform(tv[0], mask, tv[1], m.fit.T_b_a, pairs=m.pairs, config=cfg.registration_config)
        strong = usable and m.fit is not None and m.fit.num_inliers >= cfg.warn_inliers
        # A matcher fit is independent evidence: it is verified when the moved demo points land on the live surface
        # and not in free space (coverage is not required: a large or articulated object's neighbourhood holds
        # much else, e.g. a cabinet's carcass around its door)
        rc = cfg.registration_config
        verified = check is not None and check.fitness >= rc.min_fitness and check.violation <= rc.max_violation
        if tv is not None and not (cfg.registration == "fallback" and strong and verified):
            seeds = [m.fit.T_b_a] if m.fit is not None else []
            reg = register_on_table(tv[0], mask, tv[1], seeds=seeds, pairs=m.pairs, config=cfg.registration_config)
        timings[f"{kind.value}_registration"] = (
            timings.get(f"{kind.value}_registration", 0.0) + time.perf_counter() - t0
        )
        matcher_wins = (
            reg is None or not reg.accepted or (check is not None and reg.score <= check.score + rc.ambiguity)
        )
        if usable and m.fit is not None and check is not None and verified and matcher_wins:
            source = "matcher" if reg is None else "matcher+registration"
            return m.fit, m.n, m.box, _match_report(m.fit, m.n, check), source
        if reg is not None and reg.accepted:
            if reg.ambiguous:
                warns.append(
                    f"{kind.value}: the registration's yaw is ambiguous (a symmetric object without telling texture);"
                    " the smallest rotation was taken"
                )
            if m.problem or m.fit is None:
                warns.append(f"{kind.value}: transform from the tabletop registration ({m.problem or 'no matches'})")
            rep = _match_report(reg.to_fit(), m.n, reg, m.fit)
            return reg.to_fit(), m.n, reg.box, rep, "registration"
        if not final:
            raise WarpFailed("not convincing yet")  # try the full matcher
        if strong and m.fit is not None:
            # enough matches but no geometric confirmation (e.g. no table in view): the matcher, as before
            if tv is not None:
                warns.append(f"{kind.value}: {_describe(reg)}; keeping the matcher's {m.fit.num_inliers} inliers")
            return m.fit, m.n, m.box, _match_report(m.fit, m.n, check), "matcher"
        if usable and m.fit is not None and tv is None:
            return m.fit, m.n, m.box, _match_report(m.fit, m.n), "matcher"
        why = view_problem[0] if tv is None else _describe(reg)
        head = m.problem or f"{kind.value}: the matcher's fit could not be checked against the live depth"
        if not m.problem and m.fit is not None and check is not None:
            head = (
                f"{kind.value}: the matcher's {m.fit.num_inliers} inliers are not confirmed by the live depth "
                f"(fitness {check.fitness:.2f}, free-space violation {check.violation:.2f})"
            )
        raise WarpFailed(f"{head}; {why}")

    report(0.1, "matching the object")
    fit_o, n_o, box_o, rep_o, src_o = transfer(MaskKind.OBJECT, cfg.seed)
    T_lo = fit_o.T_b_a
    sources = {MaskKind.OBJECT.value: src_o}
    if src_o != "registration" and fit_o.num_inliers < cfg.warn_inliers:
        warns.append(f"object: only {fit_o.num_inliers} inliers of {n_o} matches; the transfer may be inaccurate")

    fit_s: RigidFit | None = None
    rep_s: dict[str, float] | None = None
    if traj.has_secondary:
        report(0.5, "matching the secondary object")
        fit_s, n_s, _, rep_s, src_s = transfer(MaskKind.SECONDARY, cfg.seed + 1)
        sources[MaskKind.SECONDARY.value] = src_s
        if src_s != "registration" and fit_s.num_inliers < cfg.warn_inliers:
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
        object_match=rep_o,
        secondary_match=rep_s,
        object_box_live=box_o,
        match_source=sources,
        intrinsics=IntrinsicsDoc(**live.intrinsics.to_dict()),  # type: ignore[arg-type]
        warnings=warns,
        timings=timings,
    )
