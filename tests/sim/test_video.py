"""Run videos are valid MP4 files that read back frame by frame."""

import imageio.v2 as imageio
import numpy as np
import pytest

from ditto_core.errors import SimulationError
from ditto_core.sim.video import is_mp4, write_mp4


def test_mp4_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 5, (96, 128, 3), dtype=np.uint8)
    frames = [np.full((96, 128, 3), i * 20, np.uint8) + noise for i in range(12)]
    p = write_mp4(frames, tmp_path / "run.mp4", fps=10)
    assert is_mp4(p)
    assert p.read_bytes()[4:8] == b"ftyp"
    back = [f for f in imageio.get_reader(p)]
    assert len(back) == 12 and back[0].shape == (96, 128, 3)
    # brightness ramps as written (lossy codec: compare means)
    means = [float(f.mean()) for f in back]
    assert np.all(np.diff(means) > 10)


def test_no_frames_is_an_error(tmp_path) -> None:
    with pytest.raises(SimulationError, match="no frames"):
        write_mp4([], tmp_path / "x.mp4")
    assert not is_mp4(tmp_path / "x.mp4")
