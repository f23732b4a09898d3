"""The small synthetic demonstration several core tests share (320x240, 8 frames, a gentle motion)."""

from __future__ import annotations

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
