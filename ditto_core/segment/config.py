"""Options of :func:`~ditto_core.segment.pipeline.segment_recording` (one sub-config per stage)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ditto_core.segment.hands import HandConfig
from ditto_core.segment.propagate import PropagateConfig
from ditto_core.segment.tabletop import TabletopConfig
from ditto_core.segment.timing import TimingConfig

__all__ = ["SegmentConfig"]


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
