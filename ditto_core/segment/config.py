"""Options of :func:`~ditto_core.segment.pipeline.segment_recording` (one sub-config per stage)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ditto_core.segment.hands import HandConfig
from ditto_core.segment.propagate import PropagateConfig
from ditto_core.segment.tabletop import TabletopConfig
from ditto_core.segment.timing import TimingConfig

__all__ = ["SegmentConfig", "PartConfig"]


@dataclass(frozen=True)
class PartConfig:
    """Options of :func:`split_parts`."""

    min_motion: float = 0.03  # m: the tracked part must move at least this far for the test to mean anything
    motion_fraction: float = 0.2  # test frames: the first where the part moved this fraction of its largest motion
    frames: int = 6  # at most this many test frames
    min_fraction: float = 0.15  # split only when the static and the moving part each hold this share of pixels
    depth_tolerance: float = 0.01  # m (+ 0.02 m per m^2 of depth): measured vs hypothesised depth
    color_tolerance: float = 60.0  # RGB distance of the smoothed colours, measured vs frame 0 (0: depth only)
    color_blur: int = 7  # px, box filter of the colours compared
    fill_color_ratio: float = 2.0  # unvoted pixels join the part whose colours are this much likelier (0: off)


@dataclass(frozen=True)
class SegmentConfig:
    """Options of :func:`segment_recording` (one sub-config per stage)."""

    hand: HandConfig = field(default_factory=HandConfig)
    # the deterministic plane fit: the same masks every run
    table: TabletopConfig = field(default_factory=lambda: TabletopConfig(plane_fit="numpy"))
    propagate: PropagateConfig = field(default_factory=PropagateConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    parts: PartConfig = field(default_factory=PartConfig)  # articulated objects: moving part vs carcass
    max_candidates: int = 8  # track at most this many first-frame segments (largest first)
    contact_distance: float = 0.03  # m: a segment the hand comes this close to counts as touched
    min_motion: float = 0.01  # m: a segment that moves less was not manipulated
    secondary_max_distance: float = 0.05  # m: no secondary object when every segment is farther ...
    secondary_max_distance_known: float = 0.2  # m: ... except objects already there in frame 0 (a bowl poured into)
    secondary_static_fraction: float = 0.5  # a target's pixels show the same surface as in frame 0 (static scenery)
    secondary_own_cluster: float = 0.5  # this much inside the object's frame-0 segment: its carcass, not a target
    bottom_height: float = 0.003  # m: first-frame masks grow down to this height above the table
    max_coast: int = 2  # frames a lost fast object keeps its last velocity
    coast_min_speed: float = 0.01  # m per frame: only objects moving this fast coast
    carry_min_inliers: int = 150  # fewer object inliers while held: take the motion of the holding hand
    carry_occlusion: float = 0.4  # "held": the hand covers this fraction of the rendered object and touches it
    # an object mask smaller than this fraction of its last good one, behind the hand, is "hidden in the hand"
    hidden_fraction: float = 0.15
    reclaim_radius: int = 25  # px: object-coloured hand-mask blobs this close to the object are object
    # object pixels finger_depth m in front of the object's rendered surface within finger_margin px of the hand
    # mask are the hand unless finger_reach_ratio times likelier under the object's colours than the hand's, and so
    # are the blobs of such pixels reaching there unless finger_color_ratio times (boundary.fingers_in_front)
    finger_margin: int = 6
    finger_depth: float = 0.006
    finger_color_ratio: float = 4.0
    finger_reach_ratio: float = 16.0
    reveal_slab: float = 0.05  # m: a part's other side lies at most this far in front of its back-facing model
    reclaim_tolerance: float = 0.005  # m: hand-mask pixels this close to the object's rendered surface are object
    hidden_behind_hand: float = 0.5  # ... when the hand covers this fraction of the moved last mask
    # holes of at most this many px enclosed by the object mask are object (per-pixel veto pinholes; 0 keeps them)
    max_pinhole: int = 20
    dropout_ring: int = 3  # px: the sensor's depth dropout along silhouettes and edges is at most this wide
    seed: int = 0
