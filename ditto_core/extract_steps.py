"""How trajectory extraction tracks one step between two sampled frames (paper Sec. III-A, "Object Pose
Extraction"), used by :func:`ditto_core.trajectory.extract_trajectory`.

A step is first estimated directly (:meth:`StepTracker.direct`: correspondences inside the tracked region, the
RANSAC + SVD fit, the direct refinement); a failed, weak, sparse or disputed estimate is re-estimated through the
recording's intermediate frames (:meth:`StepTracker.tracked`), and a small or hidden object together with the
hand holding it (:meth:`StepTracker.step`). Every estimate carries the frames that were tracked with the hand on
the way (:attr:`Tracked.proxied`), so the extraction can name them.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ditto_core.camera import Intrinsics, lift_depth
from ditto_core.correspondence.base import CorrespondenceMethod
from ditto_core.documents import StepMetrics
from ditto_core.errors import TrackingFailed
from ditto_core.extract_config import ExtractConfig
from ditto_core.extract_refine import refine_step
from ditto_core.free_space import free_space_violation
from ditto_core.recording import MaskKind, Recording
from ditto_core.rigid import refine_icp
from ditto_core.sampling import tracking_mask
from ditto_core.tracking import estimate_motion

__all__ = ["Estimate", "Tracked", "StepTracker", "is_good"]

# one step's motion T_b_a (4, 4; camera frame, p_b = T_b_a @ p_a) and its metrics, or the reason it failed
Estimate = tuple[np.ndarray, StepMetrics] | str
# (rgb (H, W, 3) uint8, depth (H, W) float32 metres) of a frame
FrameGetter = Callable[[int], tuple[np.ndarray, np.ndarray]]


def is_good(estimate: Estimate) -> bool:
    """Whether ``estimate`` is a motion that is not weak."""
    return not isinstance(estimate, str) and not estimate[1].weak


@dataclass(frozen=True)
class Tracked:
    """An estimate of one step and how it came about.

    ``proxied``: the frames tracked together with the hand holding the object while estimating it (the object
    nearly hidden there, or the hand asked for), whether or not their estimates were adopted. ``sparse`` and
    ``disputed`` describe a direct estimate only: its correspondences covered less than
    ``min_flow_coverage`` of the region; its refinement was rejected (divergence guard or held-out check)."""

    estimate: Estimate
    proxied: frozenset[int] = frozenset()
    sparse: bool = False
    disputed: bool = False

    def with_proxied(self, frames: Iterable[int]) -> Tracked:
        """This estimate with ``frames`` added to its proxied frames (the flags dropped)."""
        return Tracked(self.estimate, self.proxied.union(frames))


class _Pair(NamedTuple):
    mask_a: np.ndarray | None
    mask_b: np.ndarray | None
    with_hand: bool  # both masks include the hand
    proxied: frozenset[int]


class StepTracker:
    """Tracks the steps of one extraction: its recording, options, correspondence methods (``method``; regions with
    the hand: ``hand_method``) and frames (``frame``), the wall seconds per stage added to ``timings``
    (``correspondences``, ``fit``, ``refine``, ``hand_gate``, ``retrack``) and the frames never used as
    intermediate ones (``bad_frames``)."""

    def __init__(
        self,
        recording: Recording,
        cfg: ExtractConfig,
        method: CorrespondenceMethod,
        hand_method: CorrespondenceMethod,
        frame: FrameGetter,
        timings: dict[str, float],
        bad_frames: Iterable[int] = (),
    ) -> None:
        self.recording = recording
        self.cfg = cfg
        self.method = method
        self.hand_method = hand_method
        self.frame = frame
        self.timings = timings
        self.bad = {int(b) for b in bad_frames}
        self.K: Intrinsics = recording.intrinsics
        self._nested = 0  # retrack calls in progress (their time is counted once, at the outermost)

    # -- masks ----------------------------------------------------------------------------------------------
    def object_mask(self, i: int, with_hand: bool = False) -> tuple[np.ndarray | None, bool]:
        """The (H, W) bool region tracked at frame ``i`` (None: no object) and whether it includes the hand: the
        object's (:func:`tracking_mask`: with the hand when the object is nearly hidden), or with ``with_hand``
        the object and the hand mask."""
        m, hand = tracking_mask(self.recording, i, self.cfg.min_object_pixels)
        if with_hand and not hand:
            h = self.recording.mask(MaskKind.HAND, i)
            if h is not None and h.any():
                m, hand = (h if m is None else (m | h)), True
        return m, hand

    def hand_tracked(self, i: int) -> bool:
        """Whether frame ``i``'s object alone is too small and is tracked with the hand (:func:`tracking_mask`)."""
        return tracking_mask(self.recording, i, self.cfg.min_object_pixels)[1]

    def pair_masks(self, fa: int, fb: int, with_hand: bool = False) -> _Pair:
        """Both frames' regions, tracked the same way: the object alone, or the object with the hand holding it
        (asked for, or either frame's object nearly hidden)."""
        use = with_hand or self.hand_tracked(fa) or self.hand_tracked(fb)
        (ma, pa), (mb, pb) = self.object_mask(fa, use), self.object_mask(fb, use)
        return _Pair(ma, mb, use, frozenset(f for f, p in ((fa, pa), (fb, pb)) if p))

    def hands(self, fa: int, fb: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The hand masks of both frames when both show a hand (and hand tracking is on), else None."""
        if self.cfg.min_object_pixels <= 0:
            return None
        ha, hb = self.recording.mask(MaskKind.HAND, fa), self.recording.mask(MaskKind.HAND, fb)
        if ha is None or hb is None or not (bool(ha.any()) and bool(hb.any())):
            return None
        return ha, hb

    def can_add_hand(self, fa: int, fb: int) -> bool:
        return self.hands(fa, fb) is not None

    # -- estimates ------------------------------------------------------------------------------------------
    def direct(self, fa: int, fb: int, seed: int, with_hand: bool = False) -> Tracked:
        """One step estimated directly: correspondences, the rigid fit, the direct refinement (and ICP)."""
        cfg, K = self.cfg, self.K
        pair = self.pair_masks(fa, fb, with_hand)
        mask_a = pair.mask_a
        if mask_a is None:
            return Tracked(f"no object mask at frame {fa}", pair.proxied)
        (ra, da), (rb, db) = self.frame(fa), self.frame(fb)
        mask_b = pair.mask_b if cfg.mask_images else None
        try:
            fit, n_corr, tt, _ = estimate_motion(
                self.hand_method if pair.with_hand else self.method, ra, da, mask_a, rb, db, K, K,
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
            return Tracked(str(exc), pair.proxied)
        self.timings["correspondences"] += tt["correspondences"]
        self.timings["fit"] += tt["fit"]
        M = fit.T_b_a
        ratio = fit.num_inliers / max(1, n_corr)
        sparse = n_corr < cfg.min_flow_coverage * int(mask_a.sum())
        disputed = False
        weak = fit.num_inliers < cfg.min_inliers or ratio < cfg.min_inlier_ratio
        if cfg.refine and mask_b is not None and not weak:
            # weak estimates are re-tracked (subdivided, with the hand) and mostly replaced: not refined
            refined = refine_step(
                cfg, K, M, ra, da, mask_a, rb, db, mask_b, seed,
                hands=self.hands(fa, fb), tracked_with_hand=pair.with_hand, timings=self.timings,
            )  # fmt: skip
            disputed = refined is None
            M = M if refined is None else refined
        proxied = pair.proxied
        if cfg.icp_refine:
            icp_pair = self.pair_masks(fa, fb)
            proxied |= icp_pair.proxied
            if icp_pair.mask_b is not None:
                src, _ = lift_depth(da, K, mask_a)
                dst, _ = lift_depth(db, K, icp_pair.mask_b)
                M = refine_icp(src, dst, M, max_distance=cfg.icp_max_distance).T_b_a
        violation = self.free_space(da, mask_a, M, db, pair.mask_b, fb)
        if cfg.max_free_space_violation is not None and violation > cfg.max_free_space_violation:
            weak = True
        metrics = StepMetrics(
            correspondences=n_corr,
            inliers=fit.num_inliers,
            inlier_ratio=ratio,
            rmse=fit.rmse,
            weak=weak,
            free_space=violation,
        )
        return Tracked((M, metrics), proxied, sparse=sparse, disputed=disputed)

    def free_space(
        self, da: np.ndarray, mask_a: np.ndarray, M: np.ndarray, db: np.ndarray, mask_b: np.ndarray | None, fb: int
    ) -> float:
        """The fraction of ``mask_a``'s points that ``M`` moves into frame ``fb``'s free space, outside its tracked
        region ``mask_b`` and hand mask (:func:`free_space_violation`; 0.0 without ``mask_b`` or with the check
        off); its time is counted in ``timings["fit"]``."""
        if self.cfg.max_free_space_violation is None or mask_b is None:
            return 0.0
        t = time.perf_counter()
        hand = self.recording.mask(MaskKind.HAND, fb)
        allowed = mask_b if hand is None else (mask_b | hand)
        v = free_space_violation(da, mask_a, M, db, allowed, self.K, tolerance=self.cfg.free_space_tolerance)
        self.timings["fit"] += time.perf_counter() - t
        return v

    def middle(self, fa: int, fb: int) -> tuple[int | None, bool]:
        """An intermediate frame with an object mask, as close to the middle as possible (None: none), and whether
        it is tracked with the hand."""
        mid = (fa + fb) // 2
        for d in range(fb - fa):
            for g in (mid - d, mid + d):
                if fa < g < fb and g not in self.bad:
                    m, hand = self.object_mask(g)
                    if m is not None:
                        return g, hand
        return None, False

    def tracked(self, fa: int, fb: int, seed: int, depth: int, hand: bool, res: Tracked | None = None) -> Tracked:
        """The step, re-estimated through intermediate frames when the direct estimate (``res``, computed when
        not given) fails, is weak, sparse, or disputed (above ``cfg.retrack_disputed`` levels deep)."""
        cfg = self.cfg
        if res is None:
            res = self.direct(fa, fb, seed, hand)
        thin = res.sparse or (depth < cfg.retrack_disputed and res.disputed)
        if is_good(res.estimate) and not thin:
            return res
        g, g_hand = self.middle(fa, fb) if cfg.subdivide and depth < 6 else (None, False)
        if g is None:
            return res
        seen = {g} if g_hand else set()
        r1 = self.retrack(fa, g, seed + 1000 * (depth + 1), depth + 1, hand)
        r2 = self.retrack(g, fb, seed + 2000 * (depth + 1), depth + 1, hand) if not isinstance(r1.estimate, str) else r1
        kept = res.with_proxied(seen | r1.proxied | r2.proxied)
        if isinstance(r1.estimate, str) or isinstance(r2.estimate, str):
            return kept
        (M1, s1), (M2, s2) = r1.estimate, r2.estimate
        sub = StepMetrics(
            correspondences=min(s1.correspondences, s2.correspondences),
            inliers=min(s1.inliers, s2.inliers),
            inlier_ratio=min(s1.inlier_ratio, s2.inlier_ratio),
            rmse=max(s1.rmse, s2.rmse),
            weak=s1.weak or s2.weak,
            via=[*s1.via, g, *s2.via],
            free_space=max(s1.free_space, s2.free_space),
        )
        direct = res.estimate
        # a disputed direct estimate (its refinement rejected: flow and images disagree) is no better evidence
        # than a weak one: a weak sub-chain may replace it on the same terms
        doubted = isinstance(direct, str) or direct[1].weak or res.disputed
        if isinstance(direct, str) or not sub.weak or (doubted and sub.inlier_ratio > direct[1].inlier_ratio):
            return dataclasses.replace(kept, estimate=(M2 @ M1, sub))
        return kept

    def retrack(self, fa: int, fb: int, seed: int, depth: int, hand: bool) -> Tracked:
        """:meth:`tracked` beyond a step's direct estimate (through intermediate frames, or with the hand), its
        time counted in ``timings["retrack"]`` (once, however deeply nested)."""
        t = time.perf_counter()
        self._nested += 1
        try:
            return self.tracked(fa, fb, seed, depth, hand)
        finally:
            self._nested -= 1
            if self._nested == 0:
                self.timings["retrack"] += time.perf_counter() - t

    def stays_weak(self, fa: int, fb: int) -> bool:
        """Whether tracking the object alone from fa to fb is weak through any intermediate frames: it shows
        fewer than ``min_inliers`` pixels at fa (every chain's first step starts there: inliers <= pixels)
        and no frame of [fa, fb] is tracked with the hand (which would add the hand's pixels)."""
        m, hand = tracking_mask(self.recording, fa, self.cfg.min_object_pixels)
        if hand or m is None or int(m.sum()) >= self.cfg.min_inliers:
            return False
        return not any(g not in self.bad and self.hand_tracked(g) for g in range(fa + 1, fb + 1))

    def step(self, fa: int, fb: int, seed: int) -> Tracked:
        """The step ``fa -> fb`` of the trajectory: the object alone (re-tracked through intermediate frames when
        needed) or, when that is weak or fails and both frames show the hand, the object with the hand holding it.
        Its ``proxied`` frames are those of the estimates it was chosen from (none when it failed without the
        hand to try)."""
        res0 = self.direct(fa, fb, seed, False)
        res_h: Tracked | None = None
        can_hand = self.can_add_hand(fa, fb)
        if not is_good(res0.estimate) and can_hand and self.stays_weak(fa, fb):
            # The object alone cannot give a good step (too few pixels): track with the hand first and skip the
            # object-only re-tracking when that is good (the result that the order below would adopt anyway).
            res_h = self.retrack(fa, fb, seed, 0, True)
            if is_good(res_h.estimate):
                return res_h.with_proxied(res0.proxied)
        res = self.tracked(fa, fb, seed, 0, False, res0)
        est = res.estimate
        if not is_good(est) and can_hand:
            # a small or mostly hidden object: track it together with the hand holding it
            if res_h is None:
                res_h = self.retrack(fa, fb, seed, 0, True)
            est_h = res_h.estimate
            better = not isinstance(est_h, str) and (
                isinstance(est, str) or not est_h[1].weak or est_h[1].inliers > est[1].inliers
            )
            if better:
                return res_h.with_proxied(res.proxied)
            return res
        if isinstance(est, str):
            return Tracked(est)
        return res
