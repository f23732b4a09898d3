"""One simulated pick and place end to end at small resolution, through the CLI:
benchmark demo -> segmentation -> extraction -> warp onto a new live scene -> grasp -> IK -> MuJoCo."""

import json

import imageio.v2 as imageio
import pytest

from ditto_core.cli import main
from ditto_core.sim.video import is_mp4

SEED = 1  # a live coke_tray scene that this pipeline solves at 320x240 (checked; see docs/robot.md)


@pytest.mark.slow
def test_coke_tray_end_to_end(tmp_path) -> None:
    out = tmp_path / "run"
    rc = main(
        [
            "sim",
            "run",
            "--task",
            "coke_tray",
            "--seed",
            str(SEED),
            "--resolution",
            "320x240",
            "--cache",
            str(tmp_path / "demo"),
            "-o",
            str(out),
            "-q",
        ]
    )
    assert rc == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["kind"] == "ditto.run/v1" and doc["task"] == "coke_tray"
    for phase in ("warp", "grasp", "motion", "task"):
        assert doc["phases"][phase]["ok"], (phase, doc["phases"][phase]["reason"])
    assert doc["success"] is True
    assert doc["metrics"]["real_time_factor"] > 1.0  # physics faster than real time
    assert doc["timings"]["plan"] < 5.0
    video = out / doc["video"]
    assert is_mp4(video)
    frames = [f for f in imageio.get_reader(video)]
    assert len(frames) > 20 and frames[0].shape[2] == 3
