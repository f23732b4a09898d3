"""The pipeline through the API with the real core functions: extract (compared with the direct call the
CLI makes), segment with a prompt, warp, a simulated live scene, a run on the simulated Panda, and
the sample demonstration made on first start."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_testlib import TERMINAL, upload
from server_testlib import wait as wait_job

from ditto_core.documents import TrajDocument, WarpedDocument
from server.main import create_app
from server.settings import Settings
from storage.models import WarpResult

pytestmark = pytest.mark.slow


def wait(client: TestClient, job: dict) -> dict:
    """The job (a route's JobPublic JSON) once finished; the pipeline's jobs get 180 s."""
    return wait_job(client, job["id"], TERMINAL, timeout=180.0, poll=0.2)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from ditto_core.io import save_npz
    from ditto_core.synthetic import SyntheticConfig, make_live_scene, make_sequence

    root = tmp_path_factory.mktemp("synthetic")
    cfg = SyntheticConfig(width=320, height=240, fx=300, fy=300, num_frames=12, t_start=1, t_stop=11, seed=0)
    seq = make_sequence(cfg)
    live = make_live_scene(
        seq, object_shift=(0.06, -0.08), object_yaw=0.35, secondary_shift=(-0.06, 0.08), secondary_yaw=0.7
    )
    return save_npz(root / "demo.npz", seq.recording), save_npz(root / "live.npz", live.recording)


def test_extract_segment_warp_run_through_the_api(client: TestClient, synthetic: tuple[Path, Path]) -> None:
    from ditto_core.io import load_recording
    from ditto_core.trajectory import extract_trajectory

    demo_npz, live_npz = synthetic
    demo = upload(client, "demo.npz", demo_npz.read_bytes()).json()
    r = client.post(f"/api/v1/demos/{demo['id']}/extract", json={"method": "dis"})
    assert r.status_code == 202
    job = wait(client, r.json())
    assert job["status"] == "succeeded", job
    assert job["result_url"].startswith("/api/v1/trajectories/")
    traj = client.get(job["result_url"]).json()
    doc = TrajDocument.model_validate(traj["document"])
    direct = extract_trajectory(load_recording(demo_npz))  # what `ditto extract` computes
    assert doc.frames == direct.frames
    for A, B in zip(doc.poses(), direct.poses(), strict=True):  # stored depth is mm-quantised
        assert np.linalg.norm(A[:3, 3] - B[:3, 3]) < 3e-3
        assert np.degrees(np.arccos(np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1))) < 1.5
    assert traj["metrics"]["frames"] == 11 and traj["demo_id"] == demo["id"]
    assert [t["id"] for t in client.get(f"/api/v1/demos/{demo['id']}/trajectories").json()] == [traj["id"]]

    # bad options fail the job with the core's message
    r = client.post(f"/api/v1/demos/{demo['id']}/extract", json={"options": {"frames": 1}})
    job = wait(client, r.json())
    assert (job["status"], job["error"]) == ("failed", "frames must be an integer >= 2, got 1")
    r = client.post(f"/api/v1/demos/{demo['id']}/extract", json={"options": {"colour": 1}})
    job = wait(client, r.json())
    assert job["status"] == "failed" and job["error"].startswith("unknown extract option(s) ['colour']")

    live = upload(client, "live.npz", live_npz.read_bytes(), path="/api/v1/live").json()
    body = {"live_id": live["id"], "method": "sift", "options": {"min_inliers": 6}}
    r = client.post(f"/api/v1/trajectories/{traj['id']}/warp", json=body)
    assert r.status_code == 202
    job = wait(client, r.json())
    assert job["status"] == "succeeded", job
    warp = client.get(job["result_url"]).json()
    wdoc = WarpedDocument.model_validate(warp["document"])
    assert len(wdoc.frames) == 11 and warp["live_id"] == live["id"]

    # a run needs a simulated live scene: on an uploaded one it is refused at once, with the reason
    n_jobs = len(client.get("/api/v1/jobs").json())
    r = client.post("/api/v1/runs", json={"warp_id": warp["id"]})
    assert r.status_code == 409
    assert r.json()["detail"].startswith(f"warp result {warp['id']} is on an uploaded live observation")
    assert len(client.get("/api/v1/jobs").json()) == n_jobs

    r = client.post("/api/v1/live", json={"task": "coke_tray", "seed": 1, "width": 320, "height": 240})
    assert r.status_code == 202
    job = wait(client, r.json())
    assert job["status"] == "succeeded", job
    sim_live = client.get(job["result_url"]).json()
    assert (sim_live["source"], sim_live["task"], sim_live["seed"]) == ("simulated", "coke_tray", 1)
    state = client.app.state.ditto  # type: ignore[attr-defined]
    with state.db.write() as s:  # the synthetic warp, placed on the simulated scene: exercises the run plumbing
        row = WarpResult(trajectory_id=traj["id"], live_id=sim_live["id"], method="sift", document=warp["document"])
        s.add(row)
        s.flush()
        sim_warp = row.id
    job = wait(client, client.post("/api/v1/runs", json={"warp_id": sim_warp}).json())
    assert job["status"] == "succeeded", job
    run = client.get(job["result_url"]).json()
    assert set(run["phases"]) == {"warp", "grasp", "motion", "task"}
    assert run["success"] == run["phases"]["task"]["ok"]
    video = client.get(f"/api/v1/runs/{run['id']}/video")
    if run["video_url"]:
        assert video.status_code == 200 and video.headers["content-type"] == "video/mp4"
    else:
        assert (video.status_code, video.json()["detail"]) == (404, f"run {run['id']} has no video")

    # last (it changes the masks the warp used): segmentation with a prompt rewrites only the prompted frame
    r = client.post(
        f"/api/v1/demos/{demo['id']}/segment", json={"points": [{"frame": 0, "x": 100, "y": 120}], "frames": [0]}
    )
    job = wait(client, r.json())
    if job["status"] == "succeeded":
        frames = client.get(f"/api/v1/demos/{demo['id']}/frames").json()
        assert {m["source"] for m in frames[0]["masks"]} <= {"prompt"}
        assert {m["source"] for m in frames[5]["masks"]} == {"imported"}
    else:
        assert job["error"], job


def test_sample_demo_on_first_start(tmp_path: Path) -> None:
    settings = Settings(
        data_dir=tmp_path / "d", sample_demo=True, sample_resolution=(160, 120), viewer=False, workers=1
    )
    with TestClient(create_app(settings)) as client:
        jobs = client.get("/api/v1/jobs").json()
        assert [j["kind"] for j in jobs] == ["sample_demo"]
        job = wait(client, jobs[0])
        assert job["status"] == "succeeded", job
        demo = client.get(job["result_url"]).json()
        assert (demo["name"], demo["task"], demo["is_sample"], demo["layout"]) == (
            "sample: coke_tray",
            "coke_tray",
            True,
            "ours",  # the renderer's masks come along in our masks/ layout
        )
        assert demo["intrinsics"]["width"] == 160 and demo["num_frames"] > 11
    with TestClient(create_app(settings)) as client:  # not made again
        assert len(client.get("/api/v1/jobs").json()) == 1
        assert len(client.get("/api/v1/demos").json()) == 1
