"""The generator: episode layout, ground-truth self-consistency, determinism, CLI errors."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from ditto_core.bench import load_ground_truth, load_gt_mask, make_episode
from ditto_core.bench.gt import pipeline_poses
from ditto_core.camera import Intrinsics, lift_depth, project_points
from ditto_core.cli import main
from ditto_core.scenes import load_scene_file

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def episode(tiny_bench: Path) -> Path:
    return tiny_bench / "coke_tray" / "demo_0"


def _K(ep: Path) -> Intrinsics:
    d = yaml.safe_load((ep / "intrinsics.yaml").read_text())
    return Intrinsics(d["f_x"], d["f_y"], d["c_x"], d["c_y"], 320, 240)


def test_layout_is_the_ditto_layout(episode: Path) -> None:
    n = len(list((episode / "rgb").glob("*.png")))
    assert 40 <= n <= 70
    assert len(list((episode / "depth").glob("*.npy"))) == n
    d = np.load(episode / "depth" / "00000.npy")
    assert d.shape == (240, 320, 1) and d.dtype == np.float32
    invalid = ~np.isfinite(d) | (d <= 0)
    assert 0.0005 < invalid.mean() < 0.2  # dropouts exist but are not everywhere
    ts = yaml.safe_load((episode / "time_steps.yaml").read_text())
    assert 0 < ts["t_start"] < ts["t_stop"] < n
    rgb = cv2.imread(str(episode / "rgb" / "00000.png"))
    assert rgb.shape == (240, 320, 3)
    assert not (episode / "masks").exists()  # GT masks stay under gt/, the pipeline must segment itself


def _silhouette(ep: Path, frame: int) -> tuple[np.ndarray, np.ndarray]:
    gt = load_ground_truth(ep)
    spec = load_scene_file(ep / "gt" / "scene.json")
    K = _K(ep)
    pts = spec.manipulated.surface_points(40000, np.random.default_rng(0))
    T = gt.T_cam_object[frame]
    uv = np.round(project_points(pts @ T[:3, :3].T + T[:3, 3], K)).astype(int)
    sil = np.zeros((240, 320), np.uint8)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < 320) & (uv[:, 1] >= 0) & (uv[:, 1] < 240)
    sil[uv[ok, 1], uv[ok, 0]] = 1
    sil = cv2.morphologyEx(sil, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
    mask = load_gt_mask(ep, "object", frame)
    assert mask is not None
    return sil, mask


def test_gt_pose_projects_onto_gt_mask(episode: Path) -> None:
    sil, mask = _silhouette(episode, 0)  # frame 0: no hand, nothing occludes the can
    iou = (sil & mask).sum() / (sil | mask).sum()
    assert iou > 0.9, f"IoU {iou:.3f}"


def test_depth_at_mask_matches_gt_pose(episode: Path) -> None:
    gt = load_ground_truth(episode)
    spec = load_scene_file(episode / "gt" / "scene.json")
    K = _K(episode)
    mid = (gt.t_grasp + gt.t_release) // 2  # carried, partly occluded by the hand
    for frame in (0, mid):
        depth = np.load(episode / "depth" / f"{frame:05d}.npy")[..., 0]
        mask = load_gt_mask(episode, "object", frame)
        pts, _ = lift_depth(depth, K, mask)
        assert len(pts) > 100
        T = np.linalg.inv(gt.T_cam_object[frame])
        dist = spec.manipulated.surface_distance(pts @ T[:3, :3].T + T[:3, 3])
        assert np.median(dist) < 0.002 and np.percentile(dist, 90) < 0.006, (frame, np.median(dist))
    # the hand mask is disjoint from the object mask and present while carrying
    hand = load_gt_mask(episode, "hand", mid)
    assert hand is not None and hand.sum() > 50 and not (hand & load_gt_mask(episode, "object", mid)).any()
    assert not load_gt_mask(episode, "hand", 0).any()


def test_pipeline_convention_and_motions(episode: Path) -> None:
    gt = load_ground_truth(episode)
    a = gt.pipeline_anchor_frame
    P = gt.T_cam_object_pipeline
    np.testing.assert_allclose(P[a][:3, :3], np.eye(3), atol=1e-6)
    np.testing.assert_allclose(P[a][:3, 3], gt.object_centroid_cam[a], atol=1e-6)
    np.testing.assert_allclose(P, pipeline_poses(gt, a), atol=1e-6)
    # relative motions are the same in the body and in the pipeline convention
    b = gt.t_release
    np.testing.assert_allclose(P[b] @ np.linalg.inv(P[a]), gt.motion(a, b), atol=1e-6)
    # the object really moves while carried, and not before the grasp
    assert np.linalg.norm(gt.motion(a, b)[:3, 3]) > 0.1
    np.testing.assert_allclose(gt.motion(0, a), np.eye(4), atol=1e-9)
    # the grasped object is near the hand
    assert np.linalg.norm(gt.hand_grasp_cam[a] - gt.T_cam_object[a][:3, 3]) < 0.05


def _digest(ep: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(ep.rglob("*")):
        if p.is_file():
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_deterministic_per_seed(tmp_path: Path) -> None:
    a = make_episode(tmp_path / "a", "hanoi_ring", seed=5, resolution=(160, 120))
    b = make_episode(tmp_path / "b", "hanoi_ring", seed=5, resolution=(160, 120))
    c = make_episode(tmp_path / "c", "hanoi_ring", seed=5, demo_index=1, resolution=(160, 120))
    assert _digest(a) == _digest(b)
    assert _digest(a) != _digest(c)


def test_cli_unknown_task_exits_2_listing_tasks(tmp_path: Path, capsys) -> None:
    rc = main(["bench", "make", str(tmp_path / "out"), "--tasks", "juggling", "--demos", "1"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "unknown task 'juggling'" in err and "coke_tray" in err and "cabinet_open" in err
    assert main(["bench", "make", str(tmp_path / "out"), "--resolution", "big"]) == 2
