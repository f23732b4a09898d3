"""The small synthetic demonstration several core tests share (320x240, 8 frames, a gentle motion), and the
tabletop registration's view of a recording's first frame."""

from __future__ import annotations

from ditto_core.recording import Recording
from ditto_core.registration import TableView, prepare_view
from ditto_core.synthetic import SyntheticConfig, SyntheticSequence, make_sequence


def small_sequence(seed: int) -> SyntheticSequence:
    """A 320x240, 8-frame demo: the object moves 2.5 cm and turns ~0.07 rad between frames 2 and 6."""
    return make_sequence(
        SyntheticConfig(
            width=320,
            height=240,
            fx=300,
            fy=300,
            num_frames=8,
            t_start=2,
            t_stop=6,
            motion_translation=(0.02, 0.01, 0.015),
            motion_rotation=(0.0, 0.06, 0.04),
            seed=seed,
        )
    )


def first_view(rec: Recording, *, segments: bool) -> TableView:
    """:func:`ditto_core.registration.prepare_view` of frame 0 of ``rec`` (with the table's segments or not)."""
    return prepare_view(rec.rgb(0), rec.depth(0), rec.intrinsics, segments=segments)
