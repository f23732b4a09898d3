"""``ditto segment``: writes masks + time_steps.yaml, never overwrites edited/imported masks without --force."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from ditto_core.cli import main
from ditto_core.segment.sources import load_sources, mark_edited

from .synth import demo


@pytest.fixture(scope="module")
def episode(tmp_path_factory) -> Path:
    rec, _ = demo(n=16, width=192, height=144, seed=1)
    root = tmp_path_factory.mktemp("ep") / "demo"
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(rec.num_frames):
        cv2.imwrite(str(root / "rgb" / f"{i:05d}.png"), rec.rgb(i)[..., ::-1])
        np.save(root / "depth" / f"{i:05d}.npy", np.nan_to_num(rec.depth(i), nan=0.0)[..., None])
    K = rec.intrinsics
    (root / "intrinsics.yaml").write_text(yaml.safe_dump({"f_x": K.fx, "f_y": K.fy, "c_x": K.cx, "c_y": K.cy}))
    return root


def test_segment_writes_then_keeps_edited_masks_unless_forced(episode: Path, capsys) -> None:
    assert main(["segment", str(episode), "--quiet", "--no-mediapipe"]) == 0
    out = capsys.readouterr().out
    assert "written: object 16, secondary 16, hand 16" in out
    for kind in ("object", "secondary", "hand"):
        assert len(list((episode / "masks" / kind).glob("*.png"))) == 16
    ts = yaml.safe_load((episode / "time_steps.yaml").read_text())
    assert ts["t_start"] >= 0 and ts["t_stop"] > ts["t_start"]
    man = load_sources(episode)
    assert man.source(__import__("ditto_core").MaskKind.OBJECT, 3) == "auto"
    assert man.time_steps["t_start"] == "auto"

    # the user edits one mask: a re-run keeps it and says so
    p = episode / "masks" / "object" / "00003.png"
    edited = np.zeros((144, 192), np.uint8)
    edited[10:20, 10:20] = 255
    cv2.imwrite(str(p), edited)
    mark_edited(episode, "object", [3])
    assert main(["segment", str(episode), "--quiet", "--no-mediapipe"]) == 0
    out = capsys.readouterr().out
    assert "kept 1 object mask(s) that are imported or edited (frames 3); use --force to overwrite them" in out
    assert np.array_equal(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), edited)

    # --force overwrites it and marks it automatic again
    assert main(["segment", str(episode), "--quiet", "--no-mediapipe", "--force"]) == 0
    assert not np.array_equal(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), edited)
    assert load_sources(episode).source(__import__("ditto_core").MaskKind.OBJECT, 3) == "auto"


def test_unrecorded_masks_count_as_imported_and_user_timing_wins(tmp_path: Path, episode: Path, capsys) -> None:
    import shutil

    ep = tmp_path / "copy"
    shutil.copytree(episode, ep, ignore=shutil.ignore_patterns("masks", "time_steps.yaml"))
    (ep / "masks" / "hand").mkdir(parents=True)
    m = np.full((144, 192), 255, np.uint8)
    cv2.imwrite(str(ep / "masks" / "hand" / "00000.png"), m)
    (ep / "time_steps.yaml").write_text("t_start: 2\nt_stop: 9\nt_h23_object_manual: 4\n")
    assert main(["segment", str(ep), "--quiet", "--no-mediapipe"]) == 0
    out = capsys.readouterr().out
    assert "kept 1 hand mask(s)" in out and "use --force" in out
    assert "kept the t_start and t_stop already in time_steps.yaml (user, imported)" in out
    assert np.array_equal(cv2.imread(str(ep / "masks" / "hand" / "00000.png"), cv2.IMREAD_GRAYSCALE), m)
    ts = yaml.safe_load((ep / "time_steps.yaml").read_text())
    assert (ts["t_start"], ts["t_stop"]) == (4, 9)


def test_bad_prompt_is_a_clear_error(episode: Path, capsys) -> None:
    assert main(["segment", str(episode), "--prompt", "cup:1,2"]) == 2
    assert "valid kinds are object, secondary, hand" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--prompt", "object:9999,1", "point (9999, 1) on frame 0 is outside the 192x144 image"),
        ("--prompt", "object@16:10,10", "prompt on frame 16, but the recording has frames 0..15"),
        ("--box", "object:200,150,300,200", "box (200, 150, 300, 200) on frame 0 does not overlap the 192x144 image"),
    ],
)
def test_a_prompt_off_the_recording_is_a_clear_error(
    episode: Path, capsys, flag: str, value: str, message: str
) -> None:
    """Was a ValueError traceback ('zero-size array to reduction operation minimum') for a point off the image."""
    assert main(["segment", str(episode), flag, value]) == 2
    assert capsys.readouterr().err.strip() == f"ditto segment: error: {message}"
