"""Recording loaders: every layout loads, every malformed input raises a typed error naming the file."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from ditto_core.camera import lift_depth, project_points
from ditto_core.errors import InvalidRecording
from ditto_core.io import detect_layout, load_recording, save_npz, write_masks, write_time_steps
from ditto_core.recording import MaskKind, TimeSteps

DATA = Path(__file__).resolve().parents[1] / "data" / "real_tabletop"
H, W = 24, 32
INTR = {"f_x": 30.0, "f_y": 31.0, "c_x": 15.5, "c_y": 11.5}


def _rgb(i: int) -> np.ndarray:
    rng = np.random.default_rng(i)
    return rng.integers(0, 255, (H, W, 3), dtype=np.uint8)


def _depth(i: int) -> np.ndarray:
    d = np.full((H, W), 0.5 + 0.01 * i, np.float32)
    d[0, 0] = 0.0
    d[0, 1] = np.nan
    d[0, 2] = np.inf
    return d


def _write_png(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    assert cv2.imwrite(str(path), img)


def make_ditto(root: Path, n: int = 3, *, archive: bool = False) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    if archive:
        np.savez(
            root / "images.np.npz",
            rgbs_left=np.stack([_rgb(i) for i in range(n)]),
            depths=np.stack([_depth(i)[..., None] for i in range(n)]),
        )
    else:
        for i in range(n):
            _write_png(root / "rgb" / f"{i:05d}.png", _rgb(i))
            (root / "depth").mkdir(exist_ok=True)
            np.save(root / "depth" / f"{i:05d}.npy", _depth(i)[..., None])
    (root / "intrinsics.yaml").write_text(yaml.safe_dump(INTR))
    return root


def make_generic(root: Path, n: int = 3, *, video: bool = False, fmt: str = "json") -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        mm = np.round(_depth(i) * 1000)
        mm[~np.isfinite(mm)] = 0
        _write_png(root / "depth" / f"{i:05d}.png", mm.astype(np.uint16))
        if not video:
            ext = "jpg" if i % 2 else "png"
            _write_png(root / "rgb" / f"{i:05d}.{ext}", _rgb(i))
    if video:
        vw = cv2.VideoWriter(str(root / "rgb.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10, (W, H))
        for i in range(n):
            vw.write(cv2.cvtColor(_rgb(i), cv2.COLOR_RGB2BGR))
        vw.release()
    K = [[30.0, 0, 15.5], [0, 31.0, 11.5], [0, 0, 1]]
    if fmt == "json":
        (root / "intrinsics.json").write_text(json.dumps({"K": K}))
    else:
        (root / "intrinsics.yaml").write_text(yaml.safe_dump({"fx": 30.0, "fy": 31.0, "cx": 15.5, "cy": 11.5}))
    return root


def test_ditto_layout_frames_depth_and_intrinsics(tmp_path: Path) -> None:
    rec = load_recording(make_ditto(tmp_path / "ep"))
    assert rec.layout == "ditto" and rec.num_frames == 3
    assert (rec.intrinsics.fx, rec.intrinsics.fy, rec.intrinsics.cx, rec.intrinsics.cy) == (30.0, 31.0, 15.5, 11.5)
    assert (rec.intrinsics.width, rec.intrinsics.height) == (W, H)
    np.testing.assert_array_equal(rec.rgb(1), _rgb(1))
    d = rec.depth(2)
    assert d.dtype == np.float32 and d.shape == (H, W)
    assert np.isnan(d[0, :3]).all(), "0, NaN and inf depth must all become NaN"
    assert d[5, 5] == pytest.approx(0.52)
    assert rec.mask(MaskKind.OBJECT, 0) is None
    assert rec.time_steps == TimeSteps()


def test_ditto_archive_layout(tmp_path: Path) -> None:
    rec = load_recording(make_ditto(tmp_path / "ep", n=4, archive=True))
    assert rec.layout == "ditto" and rec.num_frames == 4
    np.testing.assert_array_equal(rec.rgb(3), _rgb(3))
    assert rec.depth(3)[5, 5] == pytest.approx(0.53)


def test_ditto_masks_time_steps_and_overrides(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=6)
    obj = np.zeros((H, W), np.uint8)
    obj[5:10, 5:10] = 255
    _write_png(root / "sam_refined" / "object_seg_000.png", np.dstack([obj] * 3))
    hands23_obj = np.zeros((H, W), np.uint8)
    hands23_obj[2:4, 2:4] = 1
    _write_png(root / "hands23" / "right_hand" / "masks" / "3_0_00002.png", hands23_obj)
    left = np.zeros((H, W), np.uint8)
    left[10:12, 10:12] = 255
    right = np.zeros((H, W), np.uint8)
    right[20:22, 20:22] = 255
    _write_png(root / "hands23" / "left_hand" / "masks" / "2_0_00002.png", left)
    _write_png(root / "hands23" / "right_hand" / "masks" / "2_0_00002.png", right)
    cont = np.zeros((H, W), np.uint8)
    cont[15:20, 0:5] = 9
    _write_png(root / "hands23" / "left_hand" / "masks" / "5_0_00000.png", cont)
    (root / "time_steps.yaml").write_text(
        yaml.safe_dump(
            {"t_start": 1, "t_stop": 4, "t_h23_object_manual": 2, "t_stop_manual": -1, "redirect_to_other_step": {3: 4}}
        )
    )
    rec = load_recording(root)
    assert rec.time_steps.t_start == 2, "t_h23_object_manual > -1 overrides t_start"
    assert rec.time_steps.t_stop == 4, "t_stop_manual = -1 keeps t_stop"
    assert dict(rec.time_steps.redirect) == {3: 4}
    m0 = rec.mask(MaskKind.OBJECT, 0)
    assert m0 is not None and m0.sum() == 25 and m0[5, 5]
    m2 = rec.mask(MaskKind.OBJECT, 2)
    assert m2 is not None and m2.sum() == 4, "Hands23 code 3 is the object"
    hand = rec.mask(MaskKind.HAND, 2)
    assert hand is not None and hand.sum() == 8 and hand[10, 10] and hand[20, 20], "both hands are merged"
    sec = rec.mask(MaskKind.SECONDARY, 0)
    assert sec is not None and sec.sum() == 25
    assert rec.mask(MaskKind.HAND, 1) is None


def test_our_masks_win_and_writers_round_trip(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=3)
    sam = np.zeros((H, W), np.uint8)
    sam[0:3, 0:3] = 255
    _write_png(root / "sam_refined" / "object_seg_000.png", sam)
    ours = np.zeros((H, W), bool)
    ours[10:20, 10:20] = True
    paths = write_masks(root, "object", {0: ours})
    assert paths == [root / "masks" / "object" / "00000.png"]
    assert not list((root / "masks" / "object").glob(".*.tmp")), "no temp files left behind"
    write_time_steps(root, TimeSteps(t_start=1, t_stop=2, redirect={1: 2}))
    rec = load_recording(root)
    assert rec.layout == "ours" and detect_layout(root) == "ours"
    m = rec.mask("object", 0)
    assert m is not None and np.array_equal(m, ours), "masks/ wins over sam_refined/"
    assert rec.mask("object", 1) is None, "a masks/<kind>/ folder is authoritative for its kind"
    assert rec.time_steps == TimeSteps(t_start=1, t_stop=2, redirect={1: 2})


def test_write_time_steps_drops_overrides_keeps_unknown_keys(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=5)
    (root / "time_steps.yaml").write_text(yaml.safe_dump({"t_start": 1, "t_h23_object_manual": 3, "note": "x"}))
    write_time_steps(root, TimeSteps(t_start=0, t_stop=4))
    data = yaml.safe_load((root / "time_steps.yaml").read_text())
    assert data == {"t_start": 0, "t_stop": 4, "note": "x"}
    assert load_recording(root).time_steps == TimeSteps(0, 4)


@pytest.mark.parametrize("video", [False, True])
def test_generic_layout(tmp_path: Path, video: bool) -> None:
    rec = load_recording(make_generic(tmp_path / "g", n=3, video=video, fmt="yaml" if video else "json"))
    assert rec.layout == "generic" and rec.num_frames == 3
    assert rec.intrinsics.fy == 31.0 and rec.intrinsics.cx == 15.5
    assert rec.depth(1)[5, 5] == pytest.approx(0.51)
    assert np.isnan(rec.depth(1)[0, 0])
    img = rec.rgb(1)
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    if not video:
        np.testing.assert_array_equal(rec.rgb(0), _rgb(0))  # PNG is lossless (frame 1 is a JPEG)


def test_npz_round_trip(tmp_path: Path) -> None:
    rec = load_recording(make_ditto(tmp_path / "ep", n=3))
    m = np.zeros((H, W), bool)
    m[3:6, 3:9] = True
    root = tmp_path / "ep"
    write_masks(root, MaskKind.HAND, {1: m})
    rec = load_recording(root)
    p = save_npz(tmp_path / "r.npz", rec)
    back = load_recording(p)
    assert back.layout == "npz" and back.num_frames == 3
    np.testing.assert_array_equal(back.rgb(2), rec.rgb(2))
    np.testing.assert_array_equal(back.depth(2), rec.depth(2))
    hb = back.mask("hand", 1)
    assert hb is not None and np.array_equal(hb, m)
    assert back.intrinsics == rec.intrinsics


def test_real_tabletop_frames_load_and_lift() -> None:
    for name in ("mustard", "cheezit"):
        rec = load_recording(DATA / name)
        assert rec.layout == "ditto" and rec.num_frames == 1
        K = rec.intrinsics
        assert (K.width, K.height) == (640, 480)
        d = rec.depth(0)
        pts, uv = lift_depth(d, K)
        assert 0.5 * d.size < pts.shape[0] <= d.size
        assert np.all(np.isfinite(pts))
        assert 0.2 < np.median(pts[:, 2]) < 2.0, "a table-top scene is within reach"
        np.testing.assert_allclose(project_points(pts, K), uv, atol=1e-6)


# --- errors ---------------------------------------------------------------------------------------------


def test_error_no_intrinsics(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep")
    (root / "intrinsics.yaml").unlink()
    with pytest.raises(InvalidRecording, match=r"ep: no intrinsics: expected one of intrinsics\.yaml"):
        load_recording(root)


def test_error_non_finite_intrinsics(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep")
    (root / "intrinsics.yaml").write_text("f_x: .nan\nf_y: 31\nc_x: 15\nc_y: 11\n")
    with pytest.raises(InvalidRecording, match=r"intrinsics\.yaml: non-finite intrinsics: f_x"):
        load_recording(root)


def test_error_missing_intrinsic_keys(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep")
    (root / "intrinsics.yaml").write_text("f_x: 30\n")
    with pytest.raises(InvalidRecording, match=r"intrinsics\.yaml: expected keys f_x, f_y, c_x, c_y"):
        load_recording(root)


def test_error_count_mismatch(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=3)
    (root / "depth" / "00002.npy").unlink()
    with pytest.raises(InvalidRecording, match=r"frame count mismatch: 3 rgb frames .* but 2 depth frames"):
        load_recording(root)


def test_error_size_mismatch(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=2)
    np.save(root / "depth" / "00000.npy", np.ones((H // 2, W // 2, 1), np.float32))
    with pytest.raises(InvalidRecording, match=r"size mismatch: .*00000\.png is 32x24 but .*00000\.npy is 16x12"):
        load_recording(root)


def test_error_size_mismatch_later_frame(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=2)
    np.save(root / "depth" / "00001.npy", np.ones((H // 2, W // 2, 1), np.float32))
    rec = load_recording(root)
    with pytest.raises(InvalidRecording, match=r"00001\.npy: size mismatch: depth is 16x12, rgb is 32x24"):
        rec.depth(1)


def test_error_unreadable_image(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=2)
    (root / "rgb" / "00001.png").write_bytes(b"not a png")
    rec = load_recording(root)
    with pytest.raises(InvalidRecording, match=r"rgb/00001\.png: unreadable image"):
        rec.rgb(1)


def test_error_gap_in_frame_numbers(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=3)
    shutil.move(root / "rgb" / "00001.png", root / "rgb" / "00007.png")
    with pytest.raises(InvalidRecording, match=r"rgb: frame 1 is missing"):
        load_recording(root)


def test_error_pickled_npz_refused(tmp_path: Path) -> None:
    p = tmp_path / "evil.npz"
    np.savez(p, rgb=np.array([{"a": 1}], dtype=object), depth=np.zeros((1, 2, 2), np.float32))
    with pytest.raises(InvalidRecording, match=r"evil\.npz: array 'rgb' is pickled .*refused"):
        load_recording(p)


def test_error_pickled_npy_refused(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=1)
    np.save(root / "depth" / "00000.npy", np.array([None, 1], dtype=object), allow_pickle=True)
    with pytest.raises(InvalidRecording, match=r"00000\.npy: pickled arrays are refused"):
        load_recording(root)


def test_error_no_depth_and_missing_path(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=1)
    shutil.rmtree(root / "depth")
    with pytest.raises(InvalidRecording, match=r"ep: no depth frames"):
        load_recording(root)
    with pytest.raises(InvalidRecording, match=r"nope: no such file or directory"):
        load_recording(tmp_path / "nope")


def test_error_mask_size_and_time_steps(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=3)
    write_masks(root, "object", {0: np.ones((H + 1, W), bool)})
    with pytest.raises(InvalidRecording, match=r"masks/object/00000\.png: mask is 32x25 but the images are 32x24"):
        load_recording(root).mask("object", 0)
    (root / "time_steps.yaml").write_text("t_start: 2\nt_stop: 1\n")
    with pytest.raises(InvalidRecording, match=r"time_steps\.yaml: t_stop \(1\) is before t_start \(2\)"):
        load_recording(root)
    (root / "time_steps.yaml").write_text("t_start: 0\nt_stop: 9\n")
    with pytest.raises(InvalidRecording, match=r"t_stop = 9 is out of range for 3 frames"):
        load_recording(root)


def test_error_empty_mask_on_needed_frame(tmp_path: Path) -> None:
    root = make_ditto(tmp_path / "ep", n=2)
    write_masks(root, "object", {0: np.zeros((H, W), bool)})
    rec = load_recording(root)
    with pytest.raises(InvalidRecording, match=r"the object mask of frame 0 is empty"):
        rec.require_mask("object", 0)
    with pytest.raises(InvalidRecording, match=r"no object mask for frame 1"):
        rec.require_mask("object", 1)
