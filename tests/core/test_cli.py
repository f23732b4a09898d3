"""The ``ditto extract`` / ``ditto warp`` / ``ditto extract-bench`` commands, including bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from ditto_core.cli import main
from ditto_core.cli_pipeline import parse_frame_list, parse_options
from ditto_core.documents import TrajDocument, WarpedDocument
from ditto_core.errors import InvalidConfig
from ditto_core.io import load_recording, save_episode
from ditto_core.synthetic import make_live_scene

from .synth import small_sequence


@pytest.fixture(scope="module")
def dirs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    seq = small_sequence(seed=5)
    root = tmp_path_factory.mktemp("cli")
    demo = save_episode(root / "demo", seq.recording)
    live = save_episode(root / "live", make_live_scene(seq, object_shift=(0.03, 0.0), object_yaw=0.2).recording)
    return demo, live


def test_extract_then_warp(dirs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    demo, live = dirs
    assert load_recording(demo).layout == "ours"
    traj_path = tmp_path / "traj.json"
    assert main(["extract", str(demo), "-o", str(traj_path), "--frames", "5", "--bad-frames", "3", "-q"]) == 0
    captured = capsys.readouterr()
    # frames 2..6 sampled 5 times with 3 bad: 3 -> 4, then 4 and 5 move up, and the last cannot be placed
    assert f"wrote {traj_path}: 4 frames [2, 4, 5, 6]" in captured.out
    assert "warning: sampled frame 3 is bad; using frame 4 instead" in captured.err
    traj = TrajDocument.model_validate_json(traj_path.read_text())
    assert traj.frames == [2, 4, 5, 6] and traj.bad_frames == [3] and traj.method == "dis"
    assert traj.episode == str(demo)
    warped_path = tmp_path / "warped.json"
    rc = main(
        ["warp", str(traj_path), str(live), "-o", str(warped_path), "--method", "sift", "--mixing", "normalized", "-q"]
    )
    assert rc == 0
    assert "wrote" in capsys.readouterr().out
    w = WarpedDocument.model_validate_json(warped_path.read_text())
    assert w.method == "sift" and w.mixing == "normalized" and len(w.T_cam_object) == len(traj.frames)
    assert np.isclose(w.alpha[0], 1.0, atol=1e-3)
    # the tabletop registration forced on: the transform comes from it, not the matcher
    args = ["warp", str(traj_path), str(live), "-o", str(warped_path), "--method", "sift", "--registration", "always"]
    rc = main([*args, "-q"])
    assert rc == 0 and "transforms from" in capsys.readouterr().out
    w2 = WarpedDocument.model_validate_json(warped_path.read_text())
    assert "registration" in w2.match_source.get("object", "")
    assert np.allclose(w2.T_live_demo_object, w.T_live_demo_object, atol=0.01)  # both close to the same truth


def test_extract_bench_reports_medians(dirs: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    demo, live = dirs
    assert main(["extract-bench", str(demo), "--live", str(live), "--repeats", "1", "--frames", "3",
                 "--warp-method", "sift", "--json"]) == 0  # fmt: skip
    res = json.loads(capsys.readouterr().out)
    assert res["resolution"] == "320x240" and res["frames"] == 3 and res["repeats"] == 1
    assert res["extraction_median_s"] > 0 and res["warping_median_s"] > 0
    assert "extract.correspondences" in res["stages_median_s"]


def test_bad_input_exit_code_and_message(
    dirs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    demo, live = dirs
    assert main(["extract", str(tmp_path / "missing"), "-o", str(tmp_path / "t.json")]) == 2
    assert "ditto extract: error: " in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["extract", str(tmp_path / "empty"), "-o", str(tmp_path / "t.json")]) == 2
    assert "empty: no RGB frames: expected rgb/%05d.png" in capsys.readouterr().err
    shutil.copytree(demo, tmp_path / "noK")
    (tmp_path / "noK" / "intrinsics.yaml").unlink()
    assert main(["extract", str(tmp_path / "noK"), "-o", str(tmp_path / "t.json")]) == 2
    assert "noK: no intrinsics: expected one of intrinsics.yaml" in capsys.readouterr().err
    assert main(["extract", str(demo), "-o", str(tmp_path / "t.json"), "--bad-frames", "x"]) == 2
    assert "--bad-frames must be frame numbers like 3,7 or 9-11, got 'x'" in capsys.readouterr().err
    assert main(["extract", str(demo), "-o", str(tmp_path / "t.json"), "--method", "nope", "-q"]) == 2
    assert "unknown correspondence method 'nope'; valid options are dis" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"frames": [1]}))
    assert main(["warp", str(bad), str(live), "-o", str(tmp_path / "w.json")]) == 2
    assert "bad.json: not a valid TRAJ document" in capsys.readouterr().err
    assert not (tmp_path / "t.json").exists() and not (tmp_path / "w.json").exists()


@pytest.mark.parametrize("cmd", ["extract", "warp", "extract-bench"])
def test_help(cmd: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0
    assert "usage: ditto " + cmd in capsys.readouterr().out


def test_parse_frame_list() -> None:
    assert parse_frame_list("3,7, 9-11,3") == [3, 7, 9, 10, 11]
    assert parse_frame_list("") == []
    with pytest.raises(InvalidConfig):
        parse_frame_list("5-2")


def test_parse_options_and_bad_option(
    dirs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert parse_options(["rotations=1", "preset=fast", "x=[1, 2]"]) == {"rotations": 1, "preset": "fast", "x": [1, 2]}
    with pytest.raises(InvalidConfig, match="KEY=VALUE"):
        parse_options(["oops"])
    demo, _ = dirs
    assert main(["extract", str(demo), "-o", str(tmp_path / "t.json"), "-O", "nope=1", "-q"]) == 2
    assert "unknown option(s) nope for correspondence method 'dis'" in capsys.readouterr().err
