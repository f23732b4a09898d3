"""Segmentation of a demonstration: hand, manipulated object, secondary object, grasp timing.

Paper Sec. III-A and its appendix heuristic, on the CPU and without model downloads: mediapipe hands,
table-plane clustering, prompts, flow propagation re-fitted to depth. SAM/Hands23 adapters load
local weights when configured (:mod:`ditto_core.segment.sam`, :mod:`ditto_core.segment.hands23`).
"""

from ditto_core.segment.hands import HandConfig, HandSource
from ditto_core.segment.pipeline import (
    FrameReport,
    SegmentationReport,
    SegmentationResult,
    SegmentConfig,
    segment_recording,
    warm_up,
)
from ditto_core.segment.prompts import Prompt, parse_prompt
from ditto_core.segment.propagate import PropagateConfig
from ditto_core.segment.tabletop import TabletopConfig
from ditto_core.segment.timing import TimingConfig

__all__ = [
    "FrameReport",
    "HandConfig",
    "HandSource",
    "Prompt",
    "PropagateConfig",
    "SegmentConfig",
    "SegmentationReport",
    "SegmentationResult",
    "TabletopConfig",
    "TimingConfig",
    "parse_prompt",
    "segment_recording",
    "warm_up",
]
