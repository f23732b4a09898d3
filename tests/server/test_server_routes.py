"""Every route: status codes and ``detail`` texts."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_testlib import Episodes, H, W, add_warp, mask_png, upload

from server.main import create_app
from server.settings import Settings
from storage.blobs import BlobStore

PNG = {"content-type": "image/png"}


def test_demo_list_get_patch(client: TestClient, demo: dict) -> None:
    did = demo["id"]
    assert [d["id"] for d in client.get("/api/v1/demos").json()] == [did]
    assert client.get(f"/api/v1/demos/{did}").json() == demo
    r = client.get("/api/v1/demos/999")
    assert (r.status_code, r.json()) == (404, {"detail": "demo 999 not found"})
    r = client.patch(f"/api/v1/demos/{did}", json={"name": "cup", "t_start": 0, "t_stop": 3})
    assert r.status_code == 200
    assert (r.json()["name"], r.json()["t_start"], r.json()["t_stop"]) == ("cup", 0, 3)
    r = client.patch(f"/api/v1/demos/{did}", json={"t_start": 9})
    assert (r.status_code, r.json()["detail"]) == (409, "t_start must be a frame index in 0..3, got 9")
    r = client.patch(f"/api/v1/demos/{did}", json={"t_start": 3, "t_stop": 1})
    assert (r.status_code, r.json()["detail"]) == (409, "t_start (3) must not be after t_stop (1)")
    r = client.patch(f"/api/v1/demos/{did}", json={"colour": "red"})
    assert r.status_code == 422 and r.json()["detail"][0]["type"] == "extra_forbidden"
    assert client.get(f"/api/v1/demos/{did}").json()["name"] == "cup"  # failed PATCHes changed nothing


def test_frames_and_bad_flag(client: TestClient, demo: dict) -> None:
    did = demo["id"]
    frames = client.get(f"/api/v1/demos/{did}/frames").json()
    assert [f["index"] for f in frames] == [0, 1, 2, 3]
    assert frames[1]["masks"] == [
        {"kind": "object", "source": "imported", "url": f"/api/v1/demos/{did}/frames/1/masks/object"}
    ]
    r = client.patch(f"/api/v1/demos/{did}/frames/2", json={"bad": True})
    assert r.status_code == 200 and r.json()["bad"] is True
    assert client.get(f"/api/v1/demos/{did}").json()["bad_frames"] == [2]
    r = client.patch(f"/api/v1/demos/{did}/frames/2", json={"bad": False})
    assert client.get(f"/api/v1/demos/{did}").json()["bad_frames"] == []
    r = client.patch(f"/api/v1/demos/{did}/frames/9", json={"bad": True})
    assert (r.status_code, r.json()["detail"]) == (404, f"frame 9 not found: demo {did} has frames 0..3")
    r = client.patch(f"/api/v1/demos/{did}/frames/1", json={"bad": "perhaps"})
    assert r.status_code == 422
    r = client.get(f"/api/v1/demos/{did}/frames/7/rgb")
    assert (r.status_code, r.json()["detail"]) == (404, f"frame 7 not found: demo {did} has frames 0..3")
    r = client.get("/api/v1/demos/55/frames")
    assert (r.status_code, r.json()["detail"]) == (404, "demo 55 not found")


def test_etag_304(client: TestClient, demo: dict) -> None:
    url = f"/api/v1/demos/{demo['id']}/frames/0/thumbnail"
    r = client.get(url)
    etag = r.headers["etag"]
    r2 = client.get(url, headers={"If-None-Match": etag})
    assert r2.status_code == 304 and r2.content == b""


def test_masks_put_get_delete(client: TestClient, demo: dict) -> None:
    did = demo["id"]
    url = f"/api/v1/demos/{did}/frames/1/masks/secondary"
    r = client.get(url)
    assert (r.status_code, r.json()["detail"]) == (404, f"frame 1 of demo {did} has no secondary mask")
    m = np.zeros((H, W), bool)
    m[3:9, 4:20] = True
    r = client.put(url, content=mask_png(m), headers=PNG)
    assert r.status_code == 200, r.text
    assert {"kind": "secondary", "source": "edited", "url": url} in r.json()["masks"]
    got = client.get(url)
    assert got.headers["x-mask-source"] == "edited"
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(got.content, np.uint8), 0) > 0, m)
    # replacing the imported object mask marks it edited
    r = client.put(f"/api/v1/demos/{did}/frames/1/masks/object", content=mask_png(m), headers=PNG)
    assert {"kind": "object", "source": "edited", "url": f"/api/v1/demos/{did}/frames/1/masks/object"} in r.json()[
        "masks"
    ]

    r = client.put(url, content=mask_png(np.ones((10, 10), bool)), headers=PNG)
    assert (r.status_code, r.json()["detail"]) == (422, f"mask is 10x10 but frames are {W}x{H}")
    r = client.put(url, content=b"not a png", headers=PNG)
    assert (r.status_code, r.json()["detail"]) == (422, "the mask is not a decodable PNG image")
    r = client.put(url, content=mask_png(m), headers={"content-type": "image/jpeg"})
    assert (r.status_code, r.json()["detail"]) == (415, "expected an image/png body, got content type 'image/jpeg'")
    r = client.put(url, content=b"", headers=PNG)
    assert (r.status_code, r.json()["detail"]) == (422, "empty body: expected a PNG mask")
    r = client.put(f"/api/v1/demos/{did}/frames/1/masks/tail", content=mask_png(m), headers=PNG)
    assert (r.status_code, r.json()["detail"]) == (
        404,
        "unknown mask kind 'tail': valid kinds are object, secondary, hand",
    )

    assert client.delete(url).status_code == 204
    assert client.get(url).status_code == 404
    r = client.delete(url)
    assert (r.status_code, r.json()["detail"]) == (404, f"frame 1 of demo {did} has no secondary mask")


def test_delete_demo_removes_unshared_blobs(client: TestClient, settings: Settings, episodes: Episodes) -> None:
    data = episodes.zip(episodes.ours())
    a = upload(client, "a.zip", data).json()
    b = upload(client, "b.zip", data).json()  # identical content: blobs are shared
    blobs = BlobStore(settings.blob_dir)
    n = len(list(blobs.iter_shas()))
    assert n > 0
    assert client.delete(f"/api/v1/demos/{a['id']}").status_code == 204
    assert len(list(blobs.iter_shas())) == n, "blobs still referenced by demo b must stay"
    assert client.get(f"/api/v1/demos/{b['id']}/frames/0/rgb").status_code == 200
    r = client.delete(f"/api/v1/demos/{a['id']}")
    assert (r.status_code, r.json()["detail"]) == (404, f"demo {a['id']} not found")
    assert client.delete(f"/api/v1/demos/{b['id']}").status_code == 204
    assert list(blobs.iter_shas()) == []


@pytest.mark.parametrize("delete", ["demo", "live"])
def test_deleting_a_demo_or_live_scene_removes_its_runs_videos(
    client: TestClient, settings: Settings, demo: dict, delete: str
) -> None:
    """Runs go with their warp (database cascade) when the demo or the live scene goes: their MP4s too."""
    from storage.models import Run

    state = client.app.state.ditto  # type: ignore[attr-defined]
    blobs = BlobStore(settings.blob_dir)
    video, _ = blobs.put_bytes(b"the video of the one run")
    with state.db.write() as s:
        warp = add_warp(s, demo["id"])
        s.add(Run(warp_id=warp.id, success=True, document={}, video_sha=video))
        live_id = warp.live_id
    path = f"/api/v1/demos/{demo['id']}" if delete == "demo" else f"/api/v1/live/{live_id}"
    assert client.delete(path).status_code == 204
    assert client.get("/api/v1/runs").json() == []
    assert not blobs.exists(video)


def test_missing_resources_404(client: TestClient) -> None:
    cases = {
        "/api/v1/trajectories/3": "trajectory 3 not found",
        "/api/v1/warps/4": "warp result 4 not found",
        "/api/v1/runs/5": "run 5 not found",
        "/api/v1/runs/5/video": "run 5 not found",
        "/api/v1/live/6": "live scene 6 not found",
        "/api/v1/live/6/rgb": "live scene 6 not found",
        "/api/v1/jobs/7": "job 7 not found",
        "/api/v1/jobs/7/events": "job 7 not found",
        "/api/v1/demos/8/trajectories": "demo 8 not found",
    }
    for url, detail in cases.items():
        r = client.get(url)
        assert (r.status_code, r.json()) == (404, {"detail": detail}), url
    for url, body, detail in [
        ("/api/v1/trajectories/3/warp", {"live_id": 1}, "trajectory 3 not found"),
        ("/api/v1/runs", {"warp_id": 4}, "warp result 4 not found"),
        ("/api/v1/demos/8/extract", {}, "demo 8 not found"),
        ("/api/v1/demos/8/segment", {}, "demo 8 not found"),
        ("/api/v1/jobs/7/cancel", None, "job 7 not found"),
        ("/api/v1/jobs/7/retry", None, "job 7 not found"),
    ]:
        r = client.post(url, json=body)
        assert (r.status_code, r.json()) == (404, {"detail": detail}), url
    assert client.get("/api/v1/live").json() == [] and client.get("/api/v1/runs").json() == []


def test_job_starting_routes_answer_202(client: TestClient, demo: dict) -> None:
    did = demo["id"]
    r = client.post(f"/api/v1/demos/{did}/extract", json={"method": "sift", "options": {}})
    assert r.status_code == 202
    job = r.json()
    assert (job["kind"], job["status"], job["progress"], job["result_url"]) == ("extract", "queued", 0.0, None)
    assert job["params"] == {"demo_id": did, "method": "sift", "options": {}}
    r = client.post(f"/api/v1/demos/{did}/extract")  # body optional
    assert r.status_code == 202 and r.json()["params"]["method"] == "dis"
    r = client.post(f"/api/v1/demos/{did}/segment", json={"points": [{"frame": 0, "x": 3, "y": 4, "positive": False}]})
    assert r.status_code == 202 and r.json()["kind"] == "segment"
    r = client.post(f"/api/v1/demos/{did}/segment", json={"points": [{"frame": 9, "x": 3, "y": 4}]})
    assert (r.status_code, r.json()["detail"]) == (422, f"prompt on frame 9, but demo {did} has frames 0..3")
    r = client.post("/api/v1/live", json={"task": "coke_tray", "seed": 3})
    assert r.status_code == 202
    assert (r.json()["kind"], r.json()["params"]["seed"]) == ("live_scene", 3)
    r = client.post("/api/v1/live", json={"seed": 3})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "task"
    kinds = [j["kind"] for j in client.get("/api/v1/jobs").json()]
    assert sorted(kinds) == ["extract", "extract", "live_scene", "segment"]
    assert [j["kind"] for j in client.get("/api/v1/jobs", params={"kind": "segment"}).json()] == ["segment"]


@pytest.mark.parametrize(
    ("body", "detail"),
    [
        ({"points": [{"frame": 0, "x": 32, "y": 4}]}, "point (32, 4) on frame 0 is outside the 32x24 image"),
        ({"points": [{"frame": 1, "x": 3, "y": 9999}]}, "point (3, 9999) on frame 1 is outside the 32x24 image"),
        (
            {"boxes": [{"frame": 0, "box": [40, 30, 50, 35]}]},
            "box (40, 30, 50, 35) on frame 0 does not overlap the 32x24 image",
        ),
        ({"boxes": [{"frame": 0, "box": [5, 5, 5, 9]}]}, "box (5, 5, 5, 9) on frame 0 is empty"),
        ({"frames": [0, 4]}, "frames [4] requested, but demo {did} has frames 0..3"),
    ],
)
def test_segment_request_outside_the_demo_is_refused(client: TestClient, demo: dict, body: dict, detail: str) -> None:
    """Prompts off the image and frames past the end are the request's fault: 422 at once, no job."""
    did = demo["id"]
    r = client.post(f"/api/v1/demos/{did}/segment", json=body)
    assert (r.status_code, r.json()["detail"]) == (422, detail.format(did=did))
    assert client.get("/api/v1/jobs").json() == []


def test_live_json_validation_errors_look_like_every_other_bodys(client: TestClient, demo: dict) -> None:
    """``POST /live`` parses its JSON body itself: its 422 list must match FastAPI's (loc from "body")."""
    r = client.post("/api/v1/live", json={"task": "coke_tray", "width": 5})
    assert r.status_code == 422
    (err,) = r.json()["detail"]
    assert (err["loc"], err["type"], "url" in err) == (["body", "width"], "greater_than_equal", False)
    ref = client.post(f"/api/v1/demos/{demo['id']}/extract", json={"method": 5}).json()["detail"][0]
    assert ref["loc"][0] == "body" and set(err) == set(ref) | {"ctx"}


def test_tasks_are_the_cores_and_an_unknown_one_is_refused_at_once(client: TestClient) -> None:
    from ditto_core.scenes import TASK_DESCRIPTIONS, TASKS

    r = client.get("/api/v1/tasks")
    assert r.status_code == 200
    assert r.json() == [{"name": t, "description": TASK_DESCRIPTIONS[t]} for t in TASKS]
    r = client.post("/api/v1/live", json={"task": "bogus", "seed": 0})
    assert (r.status_code, r.json()["detail"]) == (422, f"unknown task 'bogus'; valid tasks are {', '.join(TASKS)}")
    assert client.get("/api/v1/jobs").json() == []


@pytest.mark.parametrize("what", ["rgb", "thumbnail"])  # a route's blob and the cached hot read
def test_a_blob_missing_from_the_store_is_a_404_that_says_so(
    client: TestClient, settings: Settings, demo: dict, what: str
) -> None:
    (frame,) = [f for f in client.get(f"/api/v1/demos/{demo['id']}/frames").json() if f["index"] == 2]
    from storage.blobs import BlobStore
    from storage.models import Frame

    state = client.app.state.ditto  # type: ignore[attr-defined]
    with state.db.read() as s:
        row = s.query(Frame).filter_by(demo_id=demo["id"], index=2).one()
        sha = row.rgb_sha if what == "rgb" else row.thumb_sha
    BlobStore(settings.blob_dir).path(sha).unlink()
    r = client.get(frame[f"{what}_url"])
    assert (r.status_code, r.json()["detail"]) == (404, f"blob {sha[:12]}… is missing from the blob store")


def test_segment_box_corners_are_ordered(client: TestClient, demo: dict) -> None:
    r = client.post(f"/api/v1/demos/{demo['id']}/segment", json={"boxes": [{"frame": 0, "box": [20, 15, 2, 3]}]})
    assert r.status_code == 202 and r.json()["params"]["boxes"][0]["box"] == [2.0, 3.0, 20.0, 15.0]


def test_health_viewer_openapi_cors(client: TestClient) -> None:
    r = client.get("/healthz")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "database": True, "job_backend": "pool", "version": "0.1.0"}
    assert client.get("/api/v1/healthz").status_code == 200
    assert client.get("/api/v1/viewer").json() == {"url": None}
    paths = client.get("/openapi.json").json()["paths"]
    for p in ["/api/v1/demos", "/api/v1/demos/{demo_id}/frames/{index}/masks/{kind}", "/api/v1/jobs/{job_id}/events"]:
        assert p in paths
    r = client.options(
        "/api/v1/demos", headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "GET"}
    )
    assert "access-control-allow-origin" not in r.headers


def test_bearer_token(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "d", sample_demo=False, viewer=False, api_token="s3cret")
    with TestClient(create_app(settings)) as client:
        r = client.get("/api/v1/demos")
        assert r.status_code == 401
        assert r.json()["detail"] == "missing or invalid bearer token (send 'Authorization: Bearer <DITTO_API_TOKEN>')"
        assert r.headers["www-authenticate"] == "Bearer"
        assert client.get("/api/v1/demos", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert client.get("/api/v1/demos", headers={"Authorization": "Bearer s3cret"}).status_code == 200
        assert client.get("/api/v1/demos", params={"token": "s3cret"}).status_code == 200
        assert client.post("/api/v1/demos", files={"file": ("a.zip", b"x")}).status_code == 401
        assert client.get("/healthz").status_code == 200


def test_web_ui_is_served_after_the_api(client: TestClient) -> None:
    from server.main import WEBUI_DIR

    if not (WEBUI_DIR / "index.html").is_file():
        pytest.skip("webui/index.html not present")
    r = client.get("/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    r = client.get("/api/v1/nonexistent")
    assert r.status_code == 404
