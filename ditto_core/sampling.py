"""Which frames of a demonstration are tracked (paper Sec. III-A): T frames evenly between t_start and t_stop,
the dataset's redirects, bad frames (the paper's manual discard step) and frames whose object is hidden skipped.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ditto_core.errors import InvalidRecording
from ditto_core.recording import MaskKind, Recording, TimeSteps

__all__ = ["sample_frames", "sample_frames_with_masks", "tracking_mask"]


def sample_frames(
    num_frames: int, time_steps: TimeSteps, count: int, bad_frames: Sequence[int] = ()
) -> tuple[list[int], list[str]]:
    """The T sampled frame indices and warnings.

    ``count`` frames evenly spaced (rounded) between ``t_start`` (default 0) and ``t_stop`` (default the last
    frame); then the dataset's ``redirect_to_other_step``; then each bad frame is replaced by the next good,
    unused frame after it (or, at the end, the previous one). Frames are strictly increasing.

    Raises:
        InvalidRecording: the time steps are out of range or fewer than 2 good frames remain.
    """
    t0 = 0 if time_steps.t_start is None else int(time_steps.t_start)
    t1 = num_frames - 1 if time_steps.t_stop is None else int(time_steps.t_stop)
    if not 0 <= t0 <= t1 < num_frames:
        raise InvalidRecording(f"t_start={t0}, t_stop={t1} are not a valid range for {num_frames} frames")
    bad = {int(b) for b in bad_frames}
    warns: list[str] = []
    base = [int(round(x)) for x in np.linspace(t0, t1, count)]
    redirected = [int(time_steps.redirect.get(f, f)) for f in base]
    out: list[int] = []
    for f in redirected:
        g = f
        while g <= t1 and (g in bad or (out and g <= out[-1])):
            g += 1
        if g > t1:
            g = f
            while g >= t0 and (g in bad or (out and g <= out[-1])):
                g -= 1
            if g < t0 or (out and g <= out[-1]):
                warns.append(f"sampled frame {f} dropped: no good frame left between t_start={t0} and t_stop={t1}")
                continue
        if g != f:
            reason = "bad" if f in bad else "already used"
            warns.append(f"sampled frame {f} is {reason}; using frame {g} instead")
        out.append(g)
    if len(out) < 2:
        raise InvalidRecording(
            f"fewer than 2 good frames between t_start={t0} and t_stop={t1} (bad frames: {sorted(bad)})"
        )
    if len(out) < count:
        warns.append(f"only {len(out)} of {count} frames could be sampled")
    return out, warns


def tracking_mask(recording: Recording, i: int, min_pixels: int) -> tuple[np.ndarray | None, bool]:
    """The mask to track at frame i and whether it includes the hand: the object's visible pixels, or, when the
    object shows fewer than ``min_pixels`` of them and a hand mask exists, the object and the hand holding it.

    Visible means in the object mask and not in the hand mask: where the two overlap, the hand is in front of
    the object (the segmenter's mask of an object hidden in the fist is its last visible mask moved with the
    hand, drawn over the hand, ``segment.track.hidden_mask``), and those pixels move as the hand's surface, not
    the object's. Masks that never overlap (rendered ground truth) are tracked unchanged.
    """
    m = recording.mask(MaskKind.OBJECT, i)
    h = recording.mask(MaskKind.HAND, i)
    if h is not None and not h.any():
        h = None
    if m is not None and h is not None:
        m = m & ~h
    n = 0 if m is None else int(m.sum())
    if min_pixels > 0 and n < min_pixels and h is not None:
        return (h if m is None else (m | h)), True
    return (m if n > 0 else None), False


def _has_object(recording: Recording, i: int, min_pixels: int = 0) -> bool:
    return tracking_mask(recording, i, min_pixels)[0] is not None


def sample_frames_with_masks(
    recording: Recording, count: int, bad_frames: Sequence[int], min_pixels: int = 0
) -> tuple[list[int], list[str]]:
    """:func:`sample_frames`, with frames whose object mask is missing or empty (the object hidden, e.g. by the
    hand) skipped like bad frames, each with a warning. When no sampled frame has a mask at all, the frames are
    returned as they are (the missing mask is then reported by name)."""
    bad = {int(b) for b in bad_frames}
    frames, warns = sample_frames(recording.num_frames, recording.time_steps, count, sorted(bad))
    if not any(_has_object(recording, f, min_pixels) for f in frames):
        return frames, warns
    hidden: set[int] = set()
    for _ in range(recording.num_frames):
        empty = [f for f in frames if not _has_object(recording, f, min_pixels)]
        if not empty:
            break
        hidden.update(empty)
        frames, warns = sample_frames(recording.num_frames, recording.time_steps, count, sorted(bad | hidden))
    notes = [f"frame {f} has no object mask (is the object hidden?); skipped like a bad frame" for f in sorted(hidden)]
    return frames, notes + warns
