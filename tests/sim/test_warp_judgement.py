"""Shape symmetries the benchmark's judgements forgive (ObjectSpec.yaw_symmetries)."""

from __future__ import annotations

import numpy as np

from ditto_core.scenes import sample_scene
from ditto_core.scenes.spec import ObjectSpec, PartSpec


def _deg(a: np.ndarray) -> set[int]:
    return {int(round(x)) for x in np.degrees(a)}


def test_a_box_has_its_half_turn_and_a_square_box_its_quarter_turns() -> None:
    box = ObjectSpec("b", "secondary", (PartSpec("box", (0.10, 0.05, 0.03)),))
    assert _deg(box.yaw_symmetries()) == {0, 180}
    square = ObjectSpec("s", "secondary", (PartSpec("box", (0.05, 0.05, 0.03)),))
    assert _deg(square.yaw_symmetries()) == {0, 90, 180, 270}


def test_a_cylinder_turns_freely_and_an_off_axis_part_breaks_it() -> None:
    can = ObjectSpec("c", "manipulated", (PartSpec("cylinder", (0.033, 0.06)),))
    assert len(can.yaw_symmetries()) == 72  # every 5 deg
    mug = ObjectSpec(
        "m",
        "manipulated",
        (PartSpec("cylinder", (0.04, 0.05)), PartSpec("box", (0.01, 0.005, 0.03), pos=(0.05, 0.0, 0.0))),
    )
    assert _deg(mug.yaw_symmetries()) == {0}


def test_benchmark_secondaries_get_the_symmetries_of_their_shapes() -> None:
    cup = sample_scene("tennisball", 0).secondary
    assert cup is not None
    turns = _deg(cup.yaw_symmetries())
    assert 0 in turns and len(turns) > 1  # a cup of staves repeats itself
    drawer = sample_scene("drawer_open", 0).manipulated
    assert drawer.articulation is not None
    assert _deg(drawer.yaw_symmetries()) == {0}  # the joint fixes the direction
