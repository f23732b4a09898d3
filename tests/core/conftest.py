"""Fixtures of the core tests."""

from __future__ import annotations

import pytest

from ditto_core.synthetic import LiveScene, SyntheticConfig, SyntheticSequence, make_live_scene, make_sequence


@pytest.fixture(scope="module")
def seq() -> SyntheticSequence:
    """The default procedural demonstration (seed 0), built once per test module."""
    return make_sequence(SyntheticConfig(seed=0))


@pytest.fixture(scope="module")
def live_turned(seq: SyntheticSequence) -> LiveScene:
    """A live view of ``seq``'s scene with the object moved (5, -4) cm on the table and turned by 0.7 rad."""
    return make_live_scene(seq, object_shift=(0.05, -0.04), object_yaw=0.7)
