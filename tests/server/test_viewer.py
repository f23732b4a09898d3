"""The viser viewer: starts on its own port, builds scene nodes from what the database stores, and
writes the 'bad' flag of the current frame back to the database."""

from __future__ import annotations

import socket
import urllib.request
from pathlib import Path

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from ditto_core.documents import as_nested  # noqa: E402
from server.services.media import encode_depth, encode_mask, encode_rgb, encode_thumbnail  # noqa: E402
from server.settings import Settings  # noqa: E402
from server.viewer import start_viewer  # noqa: E402
from storage.blobs import BlobStore  # noqa: E402
from storage.db import Database  # noqa: E402
from storage.models import Demo, Frame, LiveScene, Mask, Trajectory, WarpResult  # noqa: E402

W, H = 64, 48
K = {"fx": 60.0, "fy": 60.0, "cx": 32.0, "cy": 24.0, "width": W, "height": H}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _pose(t: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rot_z(0.3 * t)
    T[:3, 3] = [0.05 * t, -0.02 * t, 0.6]
    return T


def _traj_doc(frames: list[int]) -> dict:
    T = [_pose(i / (len(frames) - 1)) for i in range(len(frames))]
    T = [np.linalg.inv(T[0]) @ t for t in T]
    T = [t for t in T]
    for t in T:
        t[:3, 3] += [0.0, 0.0, 0.6]
    T[0][:3, :3] = np.eye(3)
    motions = [T[i + 1] @ np.linalg.inv(T[i]) for i in range(len(T) - 1)]
    n = len(frames) - 1
    step = {"correspondences": 100, "inliers": 80, "inlier_ratio": 0.8, "rmse": 0.002, "weak": False}
    return {
        "kind": "ditto.traj/v1",
        "frames": frames,
        "start_frame": 0,
        "T_cam_object": [as_nested(t) for t in T],
        "motions": [as_nested(m) for m in motions],
        "hand_in_object": [0.0, -0.05, 0.0],
        "hand_frame": frames[1],
        "has_secondary": False,
        "inliers": [80] * n,
        "inlier_ratio": [0.8] * n,
        "rmse": [0.002] * n,
        "steps": [step] * n,
        "method": "dis",
        "intrinsics": K,
    }


@pytest.fixture
def stored(tmp_path: Path) -> tuple[Settings, dict[str, int]]:
    return make_stored(tmp_path)


def make_stored(tmp_path: Path) -> tuple[Settings, dict[str, int]]:
    """A database with one 4-frame demo (object masks), a trajectory, a simulated live scene and a warp."""
    settings = Settings(data_dir=tmp_path / "data", sample_demo=False, viewer=False, blob_fsync=False)
    db = Database(settings.resolved_database_url)
    db.migrate()
    blobs = BlobStore(settings.blob_dir, fsync=False)
    rng = np.random.default_rng(0)
    ids: dict[str, int] = {}
    with db.write() as s:
        demo = Demo(
            name="viewer-test",
            task="coke_tray",
            layout="npz",
            width=W,
            height=H,
            num_frames=4,
            **{k: K[k] for k in ("fx", "fy", "cx", "cy")},
        )
        s.add(demo)
        s.flush()
        for i in range(4):
            rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
            depth = np.full((H, W), 0.6 + 0.01 * i, np.float32)
            mask = np.zeros((H, W), bool)
            mask[10:30, 20:40] = True
            fr = Frame(
                demo_id=demo.id,
                index=i,
                rgb_sha=blobs.put_bytes(encode_rgb(rgb))[0],
                depth_sha=blobs.put_bytes(encode_depth(depth))[0],
                thumb_sha=blobs.put_bytes(encode_thumbnail(rgb, 32))[0],
            )
            s.add(fr)
            s.flush()
            s.add(Mask(frame_id=fr.id, kind="object", source="imported", sha=blobs.put_bytes(encode_mask(mask))[0]))
        traj = Trajectory(demo_id=demo.id, method="dis", config={}, document=_traj_doc([0, 2, 3]), metrics={})
        s.add(traj)
        rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
        live = LiveScene(
            name="live-test",
            source="simulated",
            task="coke_tray",
            seed=1,
            width=W,
            height=H,
            num_frames=1,
            rgb_sha=blobs.put_bytes(encode_rgb(rgb))[0],
            depth_sha=blobs.put_bytes(encode_depth(np.full((H, W), 0.7, np.float32)))[0],
            thumb_sha=blobs.put_bytes(encode_thumbnail(rgb, 32))[0],
            state={},
            **{k: K[k] for k in ("fx", "fy", "cx", "cy")},
        )
        s.add(live)
        s.flush()
        tdoc = _traj_doc([0, 2, 3])
        wdoc = {
            "frames": tdoc["frames"],
            "T_cam_object": tdoc["T_cam_object"],
            "T_cam_object_object_anchored": tdoc["T_cam_object"],
            "T_cam_object_secondary_anchored": tdoc["T_cam_object"],
            "T_live_demo_object": as_nested(np.eye(4)),
            "alpha": [0.0, 0.5, 1.0],
            "mixing": "gaussian",
            "hand_cam": [0.0, 0.0, 0.6],
            "method": "xfeat",
            "intrinsics": K,
        }
        warp = WarpResult(trajectory_id=traj.id, live_id=live.id, method="xfeat", config={}, document=wdoc)
        s.add(warp)
        s.flush()
        ids.update(demo=demo.id, trajectory=traj.id, warp=warp.id)
    db.dispose()
    return settings, ids


def test_viewer_serves_and_builds_scene_for_a_trajectory(stored: tuple[Settings, dict[str, int]]) -> None:
    settings, ids = stored
    port = _free_port()
    handle = start_viewer(settings=settings, host="127.0.0.1", port=port)
    try:
        assert handle.port == port and handle.url == f"http://127.0.0.1:{port}"
        with urllib.request.urlopen(handle.url, timeout=10) as resp:  # the viser client page
            assert resp.status == 200
            assert b"<html" in resp.read(2000).lower()
        # The latest demo and its trajectory are selected on start.
        assert handle.selection.demo_id == ids["demo"]
        assert handle.selection.trajectory_id == ids["trajectory"]
        for name in ("/demo/cloud", "/traj/frames", "/traj/path", "/traj/current", "/traj/object_points", "/traj/hand"):
            assert name in handle.nodes, f"missing scene node {name}: {sorted(handle.nodes)}"
        cloud = handle.nodes["/demo/cloud"]
        assert cloud.points.shape[1] == 3 and len(cloud.points) == W * H  # every pixel has depth
        # Object points follow the trajectory: at the last step they are moved by T[-1] @ inv(T[0]).
        doc = _traj_doc([0, 2, 3])
        T = np.asarray(doc["T_cam_object"])
        p0 = np.asarray(handle.nodes["/traj/object_points"].points, dtype=np.float64).mean(axis=0)
        handle.set_step(2)
        p2 = np.asarray(handle.nodes["/traj/object_points"].points, dtype=np.float64).mean(axis=0)
        M = T[2] @ np.linalg.inv(T[0])
        np.testing.assert_allclose(p2, M[:3, :3] @ p0 + M[:3, 3], atol=2e-3)  # float16 transport
        assert handle.selection.frame == 3  # stepping the trajectory shows its sampled frame
        np.testing.assert_allclose(handle.nodes["/traj/hand"].position, (T[2] @ [0, -0.05, 0, 1])[:3], atol=1e-6)
    finally:
        handle.stop()


def test_viewer_marks_frame_bad_in_database_and_shows_warp(stored: tuple[Settings, dict[str, int]]) -> None:
    settings, ids = stored
    handle = start_viewer(settings=settings, host="127.0.0.1", port=_free_port())
    try:
        handle.set_frame(1)
        assert handle.toggle_bad() is True
        db = Database(settings.resolved_database_url)
        with db.read() as s:
            from sqlalchemy import select

            bad = s.execute(select(Frame.index).where(Frame.demo_id == ids["demo"], Frame.bad)).scalars().all()
        assert bad == [1]
        assert handle.toggle_bad() is False
        handle.show_warp(ids["warp"])
        assert handle.selection.warp_id == ids["warp"]
        assert handle._viewer.controls.warp.value.startswith(f"{ids['warp']}:")  # type: ignore[union-attr]
        for name in ("/live/cloud", "/warp/blended", "/warp/object_anchored", "/warp/secondary_anchored", "/warp/hand"):
            assert name in handle.nodes, f"missing scene node {name}: {sorted(handle.nodes)}"
        assert "/demo/cloud" not in handle.nodes and "/traj/frames" not in handle.nodes
        # A simulated live scene: the Panda stands at its base in the observation pose (no plan stored).
        assert any(n.startswith("/robot/") for n in handle.nodes)
        handle.show_demo(ids["demo"], ids["trajectory"])
        assert "/warp/blended" not in handle.nodes and "/demo/cloud" in handle.nodes
        db.dispose()
    finally:
        handle.stop()


def test_viewer_shows_grasps_and_the_panda_along_a_stored_plan(stored: tuple[Settings, dict[str, int]]) -> None:
    from storage.models import Run

    settings, ids = stored
    q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
    q1 = [0.5, -0.3, 0.0, -2.0, 0.0, 1.8, 0.785]
    T_cam_base = np.eye(4)
    T_cam_base[:3, 3] = [0.0, 0.3, 1.0]
    grasp = np.eye(4)
    grasp[:3, 3] = [0.0, 0.0, 0.6]
    doc = {
        "success": True,
        "joint_trajectory": [q0, q1],
        "T_cam_base": as_nested(T_cam_base),
        "grasp": {"candidates": [as_nested(grasp)] * 3, "T_cam_grasp": as_nested(grasp)},
    }
    db = Database(settings.resolved_database_url)
    with db.write() as s:
        s.add(Run(warp_id=ids["warp"], success=True, phases={}, metrics={}, document=doc))
    db.dispose()
    handle = start_viewer(settings=settings, host="127.0.0.1", port=_free_port())
    try:
        handle.show_warp(ids["warp"])
        assert "/grasps/candidates" in handle.nodes and "/grasps/chosen" in handle.nodes
        robot = sorted(n for n in handle.nodes if n.startswith("/robot/"))
        assert len(robot) >= 8, robot  # link0..link7 + hand meshes
        hand = next(n for n in robot if "hand" in n)
        p0 = np.array(handle.nodes[hand].position)
        handle.set_plan_time(1)
        p1 = np.array(handle.nodes[hand].position)
        assert np.linalg.norm(p1 - p0) > 0.05  # the hand moves along the plan
        # At home the hand link is ~0.31 m in front of the base (+x) and ~0.59 m above it (+z).
        np.testing.assert_allclose(p0, T_cam_base[:3, 3] + [0.307, 0.0, 0.590], atol=0.02)
    finally:
        handle.stop()


def test_viewer_builds_the_robot_scene_from_a_run_document(stored: tuple[Settings, dict[str, int]]) -> None:
    """A RunDocument as ``run_on_robot`` writes it: T_cam_base, timed joint waypoints with the gripper
    opening, ranked grasp candidates (dicts) and the chosen grasp in the camera frame."""
    from ditto_core.documents import RunDocument
    from storage.models import Run

    settings, ids = stored
    q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    q1 = np.array([0.5, -0.3, 0.0, -2.0, 0.0, 1.8, 0.785])
    s = np.linspace(0.0, 1.0, 30)
    T_cam_base = np.eye(4)
    T_cam_base[:3, :3] = _rot_z(0.4)
    T_cam_base[:3, 3] = [0.1, 0.3, 1.0]
    grasps = []
    for i in range(5):
        g = np.eye(4)
        g[:3, :3] = _rot_z(0.2 * i)
        g[:3, 3] = [0.01 * i, 0.0, 0.6]
        grasps.append(g)
    run = RunDocument(
        success=True,
        phases={p: {"ok": True} for p in ("warp", "grasp", "motion", "task")},
        grasp={"T_base_ee": as_nested(np.linalg.inv(T_cam_base) @ grasps[2]), "width": 0.05, "rank": 2.0},
        T_cam_base=as_nested(T_cam_base),
        joint_trajectory=[
            {"t": 0.08 * k, "q": list((1 - a) * q0 + a * q1), "gripper": 0.08 if a < 0.5 else 0.03}
            for k, a in enumerate(s)
        ],
        grasp_candidates=[{"T_cam_ee": as_nested(g), "distance": 0.01 * i, "rank": i} for i, g in enumerate(grasps)],
    )
    doc = run.model_dump(mode="json")
    assert RunDocument.model_validate({k: v for k, v in doc.items() if k not in ("T_cam_base", "joint_trajectory")})
    db = Database(settings.resolved_database_url)
    with db.write() as sess:
        sess.add(Run(warp_id=ids["warp"], success=True, phases=doc["phases"], metrics={}, document=doc))
    db.dispose()
    handle = start_viewer(settings=settings, host="127.0.0.1", port=_free_port())
    try:
        handle.show_warp(ids["warp"])
        v = handle._viewer  # type: ignore[union-attr]
        slider = v.controls.plan_time  # the time slider spans the path
        assert slider.max == len(s) - 1 and not slider.disabled
        for name in ("/grasps/candidates", "/grasps/candidate_lines", "/grasps/chosen", "/grasps/chosen_lines"):
            assert name in handle.nodes, f"missing scene node {name}: {sorted(handle.nodes)}"
        assert len(handle.nodes["/grasps/candidates"].batched_positions) == 5
        assert len(handle.nodes["/grasps/candidate_lines"].points) == 5 * 4
        # The chosen grasp is drawn at the stored base applied to T_base_ee (the run's own T_cam_base).
        np.testing.assert_allclose(handle.nodes["/grasps/chosen"].position, grasps[2][:3, 3], atol=1e-6)
        robot = sorted(n for n in handle.nodes if n.startswith("/robot/"))
        assert len(robot) >= 10, robot  # links, hand and both fingers
        hand = next(n for n in robot if "hand" in n)
        finger = next(n for n in robot if "leftfinger" in n)
        p0 = np.array(handle.nodes[hand].position)
        # At q0 the hand link is ~0.31 m in front of the base (+x) and ~0.59 m above it (+z), in the base frame.
        np.testing.assert_allclose(p0, (T_cam_base @ [0.307, 0.0, 0.590, 1.0])[:3], atol=0.02)
        f0 = np.array(handle.nodes[finger].position) - p0
        handle.set_plan_time(len(s) - 1)
        p1 = np.array(handle.nodes[hand].position)
        f1 = np.array(handle.nodes[finger].position) - p1
        assert np.linalg.norm(p1 - p0) > 0.05  # the hand moves along the plan
        assert abs(np.linalg.norm(f0) - np.linalg.norm(f1)) > 0.005  # the fingers close (0.08 m -> 0.03 m)
        assert "t = 2.32 s" in v.controls.robot_info.content
    finally:
        handle.stop()
