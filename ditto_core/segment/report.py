"""What :func:`~ditto_core.segment.pipeline.segment_recording` returns: masks, timing and a report."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ditto_core.recording import MaskKind, TimeSteps
from ditto_core.segment.hands import HandSource
from ditto_core.segment.timing import TimingEstimate

__all__ = ["FrameReport", "SegmentationReport", "SegmentationResult", "frame_ranges"]


@dataclass(frozen=True)
class FrameReport:
    """What happened on one frame."""

    frame: int
    hand: HandSource  # mediapipe | fallback | none
    hand_pixels: int
    hand_distance: float  # m to the manipulated object, NaN without a hand
    displacement: float  # m of the manipulated object from its first-frame pose
    object_pixels: int
    secondary_pixels: int
    inliers: int  # rigid-fit inliers of the object's step into this frame (0 at frame 0 / lost)
    hidden: bool = False  # the object is hidden in the hand: its mask is the last visible one, moved


@dataclass(frozen=True)
class SegmentationReport:
    """Summary of a segmentation run (also shown in the UI)."""

    frames: list[FrameReport]
    object_source: str  # auto | prompt
    secondary_source: str  # auto | prompt | none
    candidates: int
    secondary_distance: float  # m, the heuristic's minimal distance (NaN when prompted / none)
    timing: TimingEstimate
    plane_inlier_ratio: float
    seconds: float  # wall, the whole call (startup_seconds included)
    warnings: list[str] = field(default_factory=list)
    # (4, 4) per frame: the tracked object's motion from frame 0 (p_t = T @ p_0, camera frame, metres)
    object_motion: list[np.ndarray] = field(default_factory=list)
    # wall / CPU seconds of starting the hand detector, included in ``seconds``: ~0.01 s, but mediapipe's import
    # (~1 s CPU, once per process) on a process's first call unless :func:`~ditto_core.segment.warm_up` ran
    startup_seconds: float = 0.0
    startup_cpu_seconds: float = 0.0

    @property
    def seconds_per_frame(self) -> float:
        return self.seconds / max(len(self.frames), 1)

    def frames_without_hand(self) -> list[int]:
        return [f.frame for f in self.frames if f.hand is HandSource.NONE]


@dataclass(frozen=True)
class SegmentationResult:
    """Masks ``{kind: {frame: (H, W) bool}}`` for every frame, the timing and a report."""

    masks: dict[MaskKind, dict[int, np.ndarray]]
    time_steps: TimeSteps
    report: SegmentationReport


def frame_ranges(frames: Sequence[int]) -> str:
    """``[0, 1, 2, 5]`` -> ``"0-2, 5"`` (sorted first)."""
    out: list[str] = []
    fs = sorted(frames)
    i = 0
    while i < len(fs):
        j = i
        while j + 1 < len(fs) and fs[j + 1] == fs[j] + 1:
            j += 1
        out.append(str(fs[i]) if i == j else f"{fs[i]}-{fs[j]}")
        i = j + 1
    return ", ".join(out)
