"""segment_recording end to end: rendered demonstrations with a hand occluding the object."""

from __future__ import annotations

import importlib

import cv2
import numpy as np
import pytest

from ditto_core.recording import MaskKind
from ditto_core.segment import HandSource, Prompt, segment_recording


def iou(a: np.ndarray | None, b: np.ndarray) -> float:
    a = np.zeros_like(b) if a is None else a
    return float((a & b).sum()) / max(float((a | b).sum()), 1.0)


def occluded_frames(gt: dict, n: int, near: int = 10) -> list[int]:
    k = np.ones((2 * near + 1, 2 * near + 1), np.uint8)
    out = []
    for i in range(n):
        h, o = gt["masks"][MaskKind.HAND][i], gt["masks"][MaskKind.OBJECT][i]
        if o.any() and (cv2.dilate(h.astype(np.uint8), k).astype(bool) & o).any():
            out.append(i)
    return out


def test_masks_and_timing_on_a_rendered_pick_and_place(synth_demo, synth_result) -> None:
    rec, gt = synth_demo
    res = synth_result
    n = rec.num_frames
    ts = res.time_steps
    assert abs(ts.t_start - gt["t_start"]) <= 2 and abs(ts.t_stop - gt["t_stop"]) <= 2
    frames = occluded_frames(gt, n)
    assert len(frames) >= 8
    obj = [iou(res.masks[MaskKind.OBJECT][i], gt["masks"][MaskKind.OBJECT][i]) for i in frames]
    sec = [iou(res.masks[MaskKind.SECONDARY].get(i), gt["masks"][MaskKind.SECONDARY][i]) for i in frames]
    assert np.mean(obj) >= 0.85 and min(obj) >= 0.75, np.round(obj, 2)
    assert np.mean(sec) >= 0.85, np.round(sec, 2)
    assert res.report.secondary_source == "auto" and res.report.object_source == "auto"
    for i in range(n):  # every frame has masks, the hand never inside the object mask
        assert not (res.masks[MaskKind.OBJECT][i] & res.masks[MaskKind.HAND][i]).any()
    hand_free = [i for i in range(n) if not gt["masks"][MaskKind.HAND][i].any()]
    assert hand_free and set(hand_free) <= set(res.report.frames_without_hand())
    assert all(res.report.frames[i].hand is not HandSource.NONE for i in frames)


def test_object_prompt_overrides_the_automatic_choice(synth_demo) -> None:
    rec, gt = synth_demo
    tray = gt["masks"][MaskKind.SECONDARY][0]
    ys, xs = np.nonzero(tray)
    res = segment_recording(rec, prompts=[Prompt(MaskKind.OBJECT, point=(float(xs.mean()), float(ys.mean())))])
    assert res.report.object_source == "prompt"
    assert iou(res.masks[MaskKind.OBJECT][0], tray) > 0.85


@pytest.mark.slow
def test_no_secondary_object_when_the_object_ends_on_the_bare_table() -> None:
    from .synth import demo

    rec, gt = demo(n=30, width=256, height=192, seed=1, tray=False)
    res = segment_recording(rec)
    assert res.report.secondary_source == "none"
    assert not any(m.any() for m in res.masks[MaskKind.SECONDARY].values())
    assert abs(res.time_steps.t_stop - gt["t_stop"]) <= 2
    obj = [iou(res.masks[MaskKind.OBJECT][i], gt["masks"][MaskKind.OBJECT][i]) for i in range(rec.num_frames)]
    assert np.mean(obj) >= 0.8, np.round(obj, 2)


@pytest.mark.slow
def test_benchmark_episode_with_hand_occlusion(tmp_path) -> None:
    make = importlib.import_module("ditto_core.bench.make")
    from ditto_core.segment.evaluate import evaluate_episode

    ep = make.make_episode(tmp_path / "coke_tray", "coke_tray", resolution=(320, 240))
    r = evaluate_episode(ep, trajectory=False)
    assert len(r["sampled_frames"]) >= 5
    assert np.mean(r["object_iou"]) >= 0.75, r["object_iou"]
    assert np.mean(r["secondary_iou"]) >= 0.75, r["secondary_iou"]
    # +-2 frames is the target at 640x480 (docs/segmentation.md); this quarter-size render allows one more
    assert abs(r["t_start_error"]) <= 2 and abs(r["t_stop_error"]) <= 3
    assert r["hand_free_reported"] == 1.0
    # the per-frame times exclude the recording's start-up (its hand detector's), reported apart
    n = r["frames"]
    assert 0 <= r["startup_cpu_seconds"] < r["total_cpu_seconds"] and 0 <= r["startup_seconds"] < r["total_seconds"]
    assert r["cpu_seconds_per_frame"] * n + r["startup_cpu_seconds"] == pytest.approx(r["total_cpu_seconds"])
    assert r["seconds_per_frame"] * n + r["startup_seconds"] == pytest.approx(r["total_seconds"])


def test_warm_up_leaves_the_start_up_to_the_detector_alone(synth_demo, synth_result) -> None:
    """After ``warm_up`` (mediapipe's import, its models' first run), a recording's start-up is its detector's
    creation only, and the masks are the same as without it (warm_up's detector is thrown away, each recording
    gets a fresh one)."""
    from ditto_core.segment import warm_up

    rec, _ = synth_demo
    warm_up()
    res = segment_recording(rec)
    again = synth_result
    rep = res.report
    assert 0 <= rep.startup_seconds < rep.seconds and rep.startup_cpu_seconds < 0.5
    for kind in MaskKind:
        assert all(np.array_equal(res.masks[kind][i], again.masks[kind][i]) for i in res.masks[kind])
