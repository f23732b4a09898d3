"""Options of trajectory extraction (:func:`ditto_core.trajectory.extract_trajectory`; re-exported there)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from ditto_core.errors import InvalidConfig

__all__ = ["ExtractConfig"]


@dataclass(frozen=True)
class ExtractConfig:
    """Options of :func:`extract_trajectory` (defaults follow the paper and its code)."""

    # T, the number of sampled frames between t_start and t_stop (the paper uses 11).
    frames: int = 11
    # Correspondence method spec within the demonstration (ditto_core.correspondence.get_method); DIS flow
    # plays RAFT's role (high recall under hand occlusion, small motions between sampled frames).
    method: str = "dis"
    # Extra options for the method (fields of its config dataclass).
    method_options: Mapping[str, Any] = field(default_factory=dict)
    # With DIS (unless method_options sets coarse_above): an object region of more pixels than this gets its flow
    # one DIS pyramid level coarser (quarter instead of half resolution, upsampled), which the direct refinement
    # then aligns; regions of object and hand (hand-tracked steps) keep the full resolution; None = never. On the
    # rendered benchmark only the cabinet door (9-50k px) and the drawer front (16-38k) exceed it, none of the
    # upscaled small objects; 40 of 50 demos bit-identical, the others within 0.11 mm / 0.0018 rad
    # (docs/core.md "Speed"). Chosen on that benchmark.
    flow_coarse_above: int | None = 15000
    # The hand-free start image used for warping (the dataset's frame 0).
    start_frame: int = 0
    # RANSAC inlier threshold in metres (5 mm in the paper's code) and its most hypotheses.
    ransac_threshold: float = 0.005
    ransac_iterations: int = 1000
    # At most this many correspondences (seeded subset) go into the rigid fit; None = all.
    max_correspondences: int | None = 20000
    # A step with fewer inliers, or a lower inlier ratio, is flagged weak (warning, kept, never replaced).
    min_inliers: int = 100
    min_inlier_ratio: float = 0.25
    # Correspondences are computed on crops around the object mask's box plus this margin (pixels, at least
    # this or half the box size), which makes dense flow ~5x faster; None = whole images.
    crop_margin: int | None = 96
    # With object masks on both frames (mask_images), the crops are tight instead: the object box plus
    # max(crop_margin_tight, half the box) pixels, b's crop centred on b's mask, and a small object is upscaled
    # by an integer factor (at most max_upscale) until its box side reaches crop_target pixels (one factor less
    # when that already gives 80 % of it, tracking._TARGET_SLACK). DIS works on
    # 8-12 px patches at half resolution: on the rendered benchmark at 320x240 (objects of 25-40 px) the plain
    # 96 px margin left fast steps with no consistent flow at all ("0 correspondences").
    crop_margin_tight: int = 16
    crop_target: int = 128
    max_upscale: int = 4
    # A large object's tight crop (half box side > this, pixels) is the union of a's box and b's re-centred box
    # widened by max(crop_margin_tight, this) instead of half the box, when that has at most 75 % of the usual
    # crop's pixels (tracking._CAP_AREA): less flow work on big objects (cabinet door, drawer, the upright paper
    # roll); None = always half the box.
    crop_context_cap: int | None = 48
    # A step that fails or is weak is re-estimated through the recording's intermediate frames (split in two,
    # recursively, down to consecutive frames): fast motions and momentary occlusions between sampled frames.
    subdivide: bool = True
    # A step whose correspondences cover less than this fraction of the tracked region's pixels in frame a
    # (the flow held on a small patch only, e.g. the 11 cm paper roll turning 0.45 rad between sampled frames:
    # 380 of 17 511 pixels, the fit 0.40 rad off) is re-estimated through the intermediate frames as well; the
    # re-tracked motion replaces it only when it is not weak (otherwise the direct, refined estimate stays).
    min_flow_coverage: float = 0.05
    # A step whose motion moves more than this fraction of frame a's object points into frame b's free space
    # (ditto_core.free_space: in front of surfaces frame b sees behind them by more than free_space_tolerance
    # metres, outside b's object and hand masks grown by 3 px) is contradicted by the depth: it is flagged weak,
    # so it is re-estimated through the intermediate frames (or with the hand) and replaced when that is not
    # weak. A consistent but false flow match of a small untextured object moved fast (a sponge lifted 10 cm
    # between sampled frames) leaves 4-28 % of its points there (4.4 %: a re-tracked half-step of sponge_tray
    # demo 0 of `ditto bench make --seed 23`); correct steps leave none with the GT masks (90 rendered demos,
    # seeds 0, 11 and 23). None = no check.
    max_free_space_violation: float | None = 0.02
    free_space_tolerance: float = 0.01
    # An object showing fewer pixels than this (hidden in the hand) is tracked together with the hand mask
    # of the same frame (the grasping hand moves rigidly with the object between t_start and t_stop), with a
    # warning; 0 disables this.
    min_object_pixels: int = 40
    # Replace everything outside the object masks of both frames by the object's mean colour before computing
    # correspondences. Dense flow then follows the (small) object instead of the static background: on the
    # synthetic test sequence DIS's median error for 24 px object motion drops from ~25 px to 0.15 px.
    mask_images: bool = True
    # Direct refinement of every step (ditto_core.direct_alignment): photometric + point-to-plane Gauss-Newton
    # of the flow + RANSAC motion on the object pixels themselves. DIS lags fast motions and follows shading
    # under positional lights; on the rendered benchmark (640x480) this takes the worst step's rotation error
    # from 0.02-0.10 rad to 0.0004-0.015 rad (docs/core.md). Run on the tracked region (the object, or the
    # object and the hand holding it) when it shows at least refine_min_pixels pixels after a 2 px erosion
    # (the sponge's thin slivers between the fingers have a wrong photometric optimum), and dropped when it
    # moves the flow estimate by more than refine_max_rotation rad or refine_max_translation m at the object
    # (a divergence; the flow estimate is kept).
    refine: bool = True
    refine_min_pixels: int = 550
    refine_max_rotation: float = 0.1
    refine_max_translation: float = 0.01
    # When the object alone is too small to refine, refine on the object and the hand mask (both frames).
    refine_with_hand: bool = True
    # A rejected refinement of the object alone is retried on the object and the hand holding it (its shape
    # fixes what the object's does not: the thin roll's spin about its own axis), with the same acceptance tests.
    refine_hand_fallback: bool = True
    # When both frames have a hand mask, the object's refinement also uses the hand's pixels (at most as many as
    # the object's), each residual weighted by this factor (0 = the object alone): the grasping hand moves with
    # the object, and with a small weight it fixes only what the object's own pixels leave nearly unobserved.
    # Measured (flow estimate -> refined, rad): hanoi_ring demo 4 frames 44 -> 47 0.017 (object alone, also
    # from the true motion) -> 0.0011, paperroll demo 1 32 -> 34 0.017 -> 0.0012, pour_cup demo 0 36 -> 39
    # 0.0017 -> 0.0029 (weight 1, the hand as part of the object: 0.022; the mug is not fixed in the hand).
    refine_hand_support: float = 0.1
    # The support assumes the hand moves rigidly with the object: it is kept only when the hand's pixels alone,
    # refined from the supported result (at most refine_hand_gate_pixels of them; trajectory.hand_slip), turn
    # less than this (rad) away from it; otherwise the object is refined alone and the hand is not used for the
    # fallback either (None: no check). Chosen from measured hand-vs-result angles: rigid grasps (paperroll,
    # hanoi_ring, sponge_tray demos 0-4, where the support helps) <= 0.0136 rad; the synthetic hand sliding
    # 0.045 rad/frame 0.035-0.145; pour_cup's mug turning in the hand up to 0.06 (and one 0.28) on some steps.
    refine_hand_gate: float | None = 0.02
    # Where the hand joins the refinement at full weight (the object too small to refine alone, a step tracked
    # on object and hand, the fallback below), its pixels count in the point-to-plane term like the object's but
    # in the photometric term only at this factor (1: plain object and hand masks' union, as before). The
    # rendered hand is untextured: its grey values are shading, which changes as it turns under the lights, and
    # on the hand's ~17 000 pixels that shading outweighs the object's few. Measured on sponge_tray demo 2, 26 -> 29
    # (the sponge shows 48 pixels after the erosion; refined from the true motion): the union's optimum is
    # 0.0121 rad off, 0.0107 with the photometric term alone, 0.0009 with the hand in the geometric term only.
    refine_hand_photometric: float = 0.0
    refine_hand_gate_pixels: int = 1000
    # Sampling and stopping of the direct refinement. An object mask of more than refine_large_above pixels in
    # frame a (the cabinet door, the drawer front: 15-50k; a hand joining as support is not counted) samples at
    # most refine_large_pixels of its pixels (and as many of the supporting hand's) instead of refine_options'
    # max_pixels (2000): its pixels spread over a wide surface, so fewer of them constrain the motion as well;
    # None = never. Never fewer than refine_min_pixels (below it every object-alone refinement counts as too
    # small: with 500 the door's steps stayed unrefined, 0.035-0.057 rad; 750 and 1000 within target). A
    # Gauss-Newton pass stops once an update turns less than refine_stop_rotation rad and moves less than
    # refine_stop_translation m (was 1e-4 / 1e-5; 20x below the step target). Chosen on the rendered benchmark
    # (docs/core.md "Speed").
    refine_large_above: int | None = 15000
    refine_large_pixels: int = 1000
    refine_stop_rotation: float = 5e-4
    refine_stop_translation: float = 5e-5
    # Accept a refinement only if a residual it did not optimise does not get worse: the correlation of a's
    # interior pixels (>= 5 px inside the masks, the refinement's own sample left out) with b at their
    # projections (direct_alignment.photometric_agreement). The thin paper roll turning upright under the hand:
    # the refinement's optimum itself was 0.10-0.13 rad off (from the true motion too), the check rejects it.
    refine_validate: bool = True
    refine_validate_slack: float = 1.2
    # A step whose refinement is rejected (divergence guard or held-out check: flow and image disagree) is
    # re-estimated through the intermediate frames like a sparse one, split at most this many levels deep for
    # that reason (0 = never; each level costs two more flows); it replaces the step only when not weak. Two
    # levels: on the thin roll (paperroll demo 2, frames 26 -> 29) and the mug (pour_cup demo 4, 37 -> 41) the
    # first split's half 27 -> 29 / 39 -> 41 still had a flow 0.13-0.19 rad off, whose correct refinement moves
    # it beyond the guard; down to consecutive frames both steps are within 0.005 rad.
    retrack_disputed: int = 2
    # Extra keyword options of refine_motion_direct (sigmas, iterations, erode, geometric_weight, max_pixels).
    refine_options: Mapping[str, Any] = field(default_factory=dict)
    # Optional point-to-point ICP (open3d) on the masked object clouds after RANSAC.
    icp_refine: bool = False
    icp_max_distance: float = 0.01
    # Largest half-size (pixels) of the window grown around the hand-mask centre until depth is valid.
    hand_max_window: int = 40
    # What a step whose rigid fit fails entirely does: "raise" TrackingFailed (default) or "identity"
    # (identity motion, flagged weak, with a warning).
    on_failure: Literal["raise", "identity"] = "raise"
    seed: int = 0

    def __post_init__(self) -> None:
        if int(self.frames) != self.frames or self.frames < 2:
            raise InvalidConfig(f"frames must be an integer >= 2, got {self.frames!r}")
        if not self.ransac_threshold > 0:
            raise InvalidConfig(f"ransac_threshold must be > 0 metres, got {self.ransac_threshold!r}")
        if self.on_failure not in ("raise", "identity"):
            raise InvalidConfig(f"on_failure must be 'raise' or 'identity', got {self.on_failure!r}")
        if self.crop_margin is not None and self.crop_margin < 0:
            raise InvalidConfig(f"crop_margin must be None or >= 0 pixels, got {self.crop_margin!r}")
        if self.crop_context_cap is not None and self.crop_context_cap < 0:
            raise InvalidConfig(f"crop_context_cap must be None or >= 0 pixels, got {self.crop_context_cap!r}")
        if self.crop_margin_tight < 0 or self.crop_target < 0:
            raise InvalidConfig("crop_margin_tight and crop_target must be >= 0 pixels")
        if self.refine_min_pixels < 0 or not (self.refine_max_rotation > 0 and self.refine_max_translation > 0):
            raise InvalidConfig("refine_min_pixels must be >= 0 and refine_max_rotation/translation > 0")
        if not self.refine_hand_support >= 0:
            raise InvalidConfig(f"refine_hand_support must be >= 0, got {self.refine_hand_support!r}")
        if self.refine_hand_gate is not None and not self.refine_hand_gate > 0:
            raise InvalidConfig(f"refine_hand_gate must be > 0 or None, got {self.refine_hand_gate!r}")
        if not 0.0 <= self.refine_hand_photometric <= 1.0:
            raise InvalidConfig(f"refine_hand_photometric must be in [0, 1], got {self.refine_hand_photometric!r}")
        if self.refine_large_above is not None and self.refine_large_above < 0:
            raise InvalidConfig(f"refine_large_above must be None or >= 0, got {self.refine_large_above!r}")
        if self.refine_large_pixels < 6:
            raise InvalidConfig(f"refine_large_pixels must be >= 6, got {self.refine_large_pixels!r}")
        if not (self.refine_stop_rotation >= 0 and self.refine_stop_translation >= 0):
            raise InvalidConfig("refine_stop_rotation and refine_stop_translation must be >= 0")
        if self.refine_hand_gate_pixels < 6:
            raise InvalidConfig(f"refine_hand_gate_pixels must be >= 6, got {self.refine_hand_gate_pixels!r}")
        if self.flow_coarse_above is not None and self.flow_coarse_above < 0:
            raise InvalidConfig(f"flow_coarse_above must be None or >= 0 pixels, got {self.flow_coarse_above!r}")
        if self.max_free_space_violation is not None and not 0.0 <= self.max_free_space_violation <= 1.0:
            raise InvalidConfig(
                f"max_free_space_violation must be None or in [0, 1], got {self.max_free_space_violation!r}"
            )
        if not self.free_space_tolerance >= 0:
            raise InvalidConfig(f"free_space_tolerance must be >= 0 metres, got {self.free_space_tolerance!r}")
        if int(self.max_upscale) != self.max_upscale or self.max_upscale < 1:
            raise InvalidConfig(f"max_upscale must be an integer >= 1, got {self.max_upscale!r}")

    def to_dict(self) -> dict[str, object]:
        d = dataclasses.asdict(self)
        d["method_options"] = dict(self.method_options)
        d["refine_options"] = dict(self.refine_options)
        return d
