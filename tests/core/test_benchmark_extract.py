"""Default extraction (ExtractConfig(): 11 frames, DIS, masked images) on rendered DITTO-Sim demos vs ground truth,
and the cheap-first XFeat warp (speed and accuracy) on the procedural sequence.

Regression for the web UI's first Extract click: the server's sample demo (coke_tray, seed 0, 320x240) used to
end with "step 4 (frames 22 -> 25): only 0 correspondences"."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from ditto_core.errors import TrackingFailed
from ditto_core.recording import MaskKind
from ditto_core.rigid import rotation_angle
from ditto_core.trajectory import ExtractConfig, extract_trajectory

os.environ.setdefault("MUJOCO_GL", "egl")


def _errors(episode: Path, config: ExtractConfig | None = None) -> tuple[object, np.ndarray, np.ndarray]:
    """TRAJ and per-step (rot rad, trans m at the object) errors: step and chained, vs the episode's gt/."""
    from ditto_core.bench.gt import load_ground_truth
    from ditto_core.io import load_recording

    gt = load_ground_truth(episode)
    traj = extract_trajectory(load_recording(episode), config or ExtractConfig())
    P, fr = traj.poses(), traj.frames
    step, chain = [], []
    for k in range(len(fr) - 1):
        for rows, est, true, p in (
            (step, P[k + 1] @ np.linalg.inv(P[k]), gt.motion(fr[k], fr[k + 1]), P[k][:3, 3]),
            (chain, P[k + 1] @ np.linalg.inv(P[0]), gt.motion(fr[0], fr[k + 1]), P[0][:3, 3]),
        ):
            ph = np.append(p, 1.0)
            rows.append((rotation_angle(est[:3, :3] @ true[:3, :3].T), np.linalg.norm((est @ ph - true @ ph)[:3])))
    return traj, np.array(step), np.array(chain)


@pytest.fixture(scope="module")
def episodes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from ditto_core.bench.make import make_episode

    root = tmp_path_factory.mktemp("bench_eps")
    return {
        task: make_episode(root / task, task, seed=0, resolution=(320, 240), write_masks=True)
        for task in ("coke_tray", "drawer_open", "tennisball")
    }


@pytest.mark.slow
def test_default_extraction_meets_targets_on_drawer(episodes: dict[str, Path]) -> None:
    traj, step, chain = _errors(episodes["drawer_open"])
    assert not any(s.weak for s in traj.steps)  # type: ignore[attr-defined]
    assert step[:, 0].max() < 0.01 and step[:, 1].max() < 0.002  # per step < 0.01 rad / 2 mm
    assert chain[:, 0].max() < 0.03 and chain[:, 1].max() < 0.005  # chained < 0.03 rad / 5 mm


@pytest.mark.slow
def test_default_extraction_succeeds_on_the_sample_demo(episodes: dict[str, Path]) -> None:
    # the server's sample demo: must not raise. DIS alone lags the can's three fastest steps (0.02-0.06 rad
    # about its axis, docs/core.md); with the direct refinement (on the can and the hand holding it, since the
    # can shows too few pixels at 320x240) every step and the chained poses are within the targets
    traj, step, chain = _errors(episodes["coke_tray"])
    assert len(traj.frames) == 11  # type: ignore[attr-defined]
    assert step[:, 1].max() < 0.002 and chain[:, 1].max() < 0.005
    assert step[:, 0].max() < 0.01 and chain[:, 0].max() < 0.03


@pytest.mark.slow
def test_direct_refinement_meets_the_targets_on_the_can_at_640(tmp_path: Path) -> None:
    # 640x480 (the resolution): DIS lags the fast, hand-occluded steps of the can (0.02-0.04 rad each,
    # about its axis); the photometric + point-to-plane refinement of each step brings them within the targets
    from ditto_core.bench.make import make_episode

    ep = make_episode(tmp_path / "coke", "coke_tray", seed=0, resolution=(640, 480), write_masks=True)
    _, step0, chain0 = _errors(ep, ExtractConfig(refine=False))
    _, step, chain = _errors(ep)
    assert step[:, 0].max() < 0.01 and step[:, 1].max() < 0.002  # per step < 0.01 rad / 2 mm
    assert chain[:, 0].max() < 0.03 and chain[:, 1].max() < 0.005  # chained < 0.03 rad / 5 mm
    assert step[:, 0].max() < step0[:, 0].max() / 3 and chain[:, 0].max() < chain0[:, 0].max() / 3


@pytest.mark.slow
def test_object_hidden_in_the_hand_is_tracked_with_the_hand(episodes: dict[str, Path]) -> None:
    # the tennis ball shows 2-20 px for most of the demo: it used to fail; now it is tracked with the hand
    traj, step, chain = _errors(episodes["tennisball"])
    assert any("tracked together with the hand" in w for w in traj.warnings)  # type: ignore[attr-defined]
    assert chain[:, 1].max() < 0.005 and chain[:, 0].max() < 0.05


@pytest.mark.slow
def test_unusable_step_names_frames_and_remedy(episodes: dict[str, Path]) -> None:
    from dataclasses import replace

    from ditto_core.io import load_recording

    rec = load_recording(episodes["coke_tray"])
    base = rec.load_mask

    def no_hand_tiny(kind: MaskKind, i: int) -> np.ndarray | None:
        m = base(kind, i)
        if kind == MaskKind.HAND or m is None:
            return None
        if i > 20:  # the object vanishes to 3 pixels from frame 21 on
            vs, us = np.nonzero(m)
            m = np.zeros_like(m)
            m[vs[:3], us[:3]] = True
        return m

    with pytest.raises(TrackingFailed, match=r"step \d+ \(frames \d+ -> \d+\): .*mark frame \d+ bad"):
        extract_trajectory(replace(rec, load_mask=no_hand_tiny), ExtractConfig())


@pytest.mark.slow
def test_warp_cheap_first_is_faster_and_as_accurate() -> None:
    from ditto_core.correspondence import get_method
    from ditto_core.synthetic import SyntheticConfig, make_live_scene, make_sequence
    from ditto_core.warp import WarpConfig, warp_trajectory

    seq = make_sequence(SyntheticConfig(num_frames=12, t_start=2, t_stop=10, seed=3))
    live = make_live_scene(seq, object_shift=(0.05, 0.03), object_yaw=0.2)
    traj = extract_trajectory(seq.recording, ExtractConfig(frames=4))
    get_method("xfeat")  # model loading outside the timing
    warp_trajectory(traj, seq.recording, live.recording, WarpConfig(cheap_first=True))  # warm-up: caches
    out = {}
    for cheap in (False, True):
        t = time.process_time()
        w = warp_trajectory(traj, seq.recording, live.recording, WarpConfig(cheap_first=cheap))
        out[cheap] = (time.process_time() - t, np.asarray(w.T_live_demo_object))
    T_true = live.T_live_demo_object
    for _, T in out.values():
        assert rotation_angle(T[:3, :3] @ T_true[:3, :3].T) < 0.05
        assert np.linalg.norm(T[:3, 3] - T_true[:3, 3]) < 0.01
    assert np.allclose(out[True][1], out[False][1], atol=1e-3)  # same fit: the first pass had enough inliers
    print("warp CPU s: full search", out[False][0], "cheap first", out[True][0])
    # CPU seconds of torch's threads swing 5x with the machine's load (spin-waiting), so only the ratio is
    # checked here; `ditto extract-bench` measures the absolute time (docs/core.md)
    assert out[True][0] < out[False][0]
