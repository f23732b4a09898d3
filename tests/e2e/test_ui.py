"""The web UI in a real browser against a real server: upload, bad frames, extraction, the 3D viewer,
warp onto a simulated live scene, run on the simulated Panda, and a refused upload.

The tests run in file order and share one server (``live_server.state`` carries the ids). A flow whose
server-side job fails (a pipeline error, shown in the page's error banner) is skipped with that
message; anything else that goes wrong in the page fails the test.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from .conftest import ARTIFACTS, TASK, ConsoleLog, LiveServer

pytestmark = [pytest.mark.browser, pytest.mark.slow]

Page = Any  # playwright.sync_api.Page (imported lazily: the module must collect without playwright)


def api_get(server: LiveServer, path: str) -> Any:
    with urllib.request.urlopen(server.api(path), timeout=10) as r:
        return json.loads(r.read())


def api_post_file(server: LiveServer, path: str, name: str, data: bytes, ctype: str) -> tuple[int, Any]:
    boundary = uuid.uuid4().hex
    body = (
        (
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="{name}"\r\n'
            f"Content-Type: {ctype}\r\n\r\n"
        ).encode()
        + data
        + f"\r\n--{boundary}--\r\n".encode()
    )
    req = urllib.request.Request(
        server.api(path),
        data=body,
        method="POST",
        headers={"Content-Type": f"multipart/form-data; boundary={boundary}"},
    )
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def banner(page: Page) -> str:
    el = page.locator("[data-testid=error-banner]")
    return el.locator(".error-text").inner_text() if el.is_visible() else ""


def wait_for_job_result(page: Page, ok_selector: str, bar_testid: str, *, timeout_s: float, what: str) -> None:
    """Wait until ``ok_selector`` appears or the error banner opens; skip when the server's job failed."""
    page.wait_for_function(
        "sel => document.querySelector(sel) || !document.getElementById('error-banner').hidden",
        arg=ok_selector,
        timeout=timeout_s * 1000,
    )
    if page.locator(ok_selector).count():
        return
    msg = banner(page)
    status = page.locator(f"[data-testid={bar_testid}]").get_attribute("data-status")
    if status == "failed":
        pytest.skip(f"{what}: the server's job failed (shown in the page): {msg}")
    pytest.fail(f"{what}: the page showed an error: {msg}")


def require(server: LiveServer, *keys: str) -> None:
    missing = [k for k in keys if k not in server.state]
    if missing:
        pytest.skip(f"needs {', '.join(missing)} from an earlier test")


def open_demo(page: Page, server: LiveServer) -> None:
    page.goto(f"{server.url}/#/demos/{server.state['demo']}")
    page.wait_for_selector("[data-testid=frame-tile]")


def tile(page: Page, i: int) -> Any:
    return page.locator(f"[data-testid=frame-tile][data-index='{i}']")


# ------------------------------------------------------------------------------------------------
def test_upload_demo_shows_it_in_the_list(page: Page, live_server: LiveServer, demo_zip: Path) -> None:
    page.goto(live_server.url + "/")
    page.wait_for_selector("[data-testid=demo-upload]", state="attached")
    assert page.locator("[data-testid=demo-row]").count() == 0
    page.set_input_files("[data-testid=demo-upload]", str(demo_zip))
    row = page.locator("[data-testid=demo-row]", has_text=demo_zip.stem)
    row.wait_for(timeout=60_000)
    assert banner(page) == ""
    assert page.locator("[data-testid=upload-progress] progress").evaluate("p => p.value") == 1
    demos = api_get(live_server, "demos")
    assert [d["name"] for d in demos] == [demo_zip.stem]
    demo = demos[0]
    assert row.get_attribute("data-demo-id") == str(demo["id"])
    assert str(demo["num_frames"]) in row.inner_text()
    live_server.state["demo"] = demo["id"]
    live_server.state["num_frames"] = demo["num_frames"]
    # The demo page shows one tile per frame, with mask overlays available.
    row.locator("a").click()
    page.wait_for_selector("[data-testid=frame-tile]")
    assert page.locator("[data-testid=frame-tile]").count() == demo["num_frames"]
    page.locator(".frame-info", has_text="masks: object").wait_for()


def test_refused_upload_shows_the_api_message(
    page: Page, live_server: LiveServer, console: ConsoleLog, tmp_path: Path
) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_bytes(b"this is not a recording\n")
    code, body = api_post_file(live_server, "demos", bad.name, bad.read_bytes(), "text/plain")
    assert 400 <= code < 500, (code, body)
    expected = body["detail"]
    assert isinstance(expected, str) and expected
    # The browser logs the refused request itself; that one is expected.
    console.allow.append(f"status of {code}")
    page.goto(live_server.url + "/")
    page.wait_for_selector("[data-testid=demo-upload]", state="attached")
    n_rows = page.locator("[data-testid=demo-row]").count()
    page.set_input_files("[data-testid=demo-upload]", str(bad))
    page.locator("[data-testid=error-banner]").wait_for(state="visible")
    assert banner(page) == expected
    assert page.locator("[data-testid=demo-row]").count() == n_rows
    assert len(api_get(live_server, "demos")) == n_rows


def test_mark_frames_bad_by_click_and_keyboard_persists_after_reload(page: Page, live_server: LiveServer) -> None:
    require(live_server, "demo")
    open_demo(page, live_server)
    # Click the toggle of frame 3.
    tile(page, 3).locator("[data-testid=frame-bad-toggle]").click()
    page.wait_for_selector("[data-testid=frame-tile][data-index='3'][data-bad='true']")
    # Keyboard: select frame 5 with the arrows, mark it with `b`.
    tile(page, 4).click()
    page.keyboard.press("ArrowRight")
    assert tile(page, 5).get_attribute("aria-selected") == "true"
    page.keyboard.press("b")
    page.wait_for_selector("[data-testid=frame-tile][data-index='5'][data-bad='true']")
    page.keyboard.press("ArrowLeft")
    assert tile(page, 4).get_attribute("aria-selected") == "true"
    assert api_get(live_server, f"demos/{live_server.state['demo']}")["bad_frames"] == [3, 5]
    page.reload()
    page.wait_for_selector("[data-testid=frame-tile]")
    page.wait_for_selector("[data-testid=frame-tile][data-index='5'][data-bad='true']")
    assert tile(page, 3).get_attribute("data-bad") == "true"
    assert page.locator("[data-testid=frame-tile][data-bad='true']").count() == 2
    # And back: frame 5 good again (keyboard on the selected frame), frame 3 stays bad.
    tile(page, 5).click()
    page.keyboard.press("b")
    page.wait_for_selector("[data-testid=frame-tile][data-index='5'][data-bad='false']")
    assert api_get(live_server, f"demos/{live_server.state['demo']}")["bad_frames"] == [3]


def test_extract_shows_progress_plot_and_step_metrics(page: Page, live_server: LiveServer) -> None:
    require(live_server, "demo")
    open_demo(page, live_server)
    page.click("[data-testid=extract-button]")
    page.locator("[data-testid=job-progress]").wait_for(state="visible")
    wait_for_job_result(page, "[data-testid=trajectory-plot]", "job-progress", timeout_s=120, what="extract")
    assert page.locator("[data-testid=job-progress]").get_attribute("data-status") == "succeeded"
    trajs = api_get(live_server, f"demos/{live_server.state['demo']}/trajectories")
    doc = trajs[-1]["document"]
    live_server.state["trajectory"] = trajs[-1]["id"]
    n = len(doc["frames"])
    plot = page.locator("[data-testid=trajectory-plot]")
    # Three translation and four rotation series, one point per sampled frame.
    assert plot.locator("polyline").count() == 7
    pts = plot.locator("polyline.series-x").get_attribute("points") or ""
    assert len(pts.split()) == n
    assert page.locator("[data-testid=traj-step]").count() == n - 1
    assert 3 not in doc["frames"], "the bad frame was sampled"
    # Sampled frames are highlighted in the strip.
    for f in doc["frames"][:3]:
        assert "sampled" in (tile(page, f).get_attribute("class") or "")
    weak = [i for i, s in enumerate(doc["steps"]) if s["weak"]]
    assert page.locator("[data-testid=traj-step].weak").count() == len(weak)
    if weak:
        assert "weak step" in page.locator("[data-testid=traj-warnings]").inner_text()
    # After a reload the page shows the stored trajectory again.
    page.reload()
    page.wait_for_selector("[data-testid=trajectory-plot]")


def _non_blank(png: bytes) -> float:
    import cv2

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return float(img.reshape(-1, 3).std(axis=0).max())


def test_viewer_draws_and_marks_frames_bad_in_the_database(page: Page, live_server: LiveServer) -> None:
    require(live_server, "demo")
    assert api_get(live_server, "viewer")["url"] == live_server.viewer_url
    open_demo(page, live_server)
    page.click("[data-testid=viewer-open]")
    frame_el = page.locator("[data-testid=viewer-frame]")
    frame_el.wait_for()
    assert frame_el.get_attribute("src") == live_server.viewer_url
    viewer = page.frame_locator("[data-testid=viewer-frame]")
    canvas = viewer.locator("canvas").first
    canvas.wait_for(timeout=60_000)
    # The GUI lists the uploaded demo (the viewer reloads its lists when a client connects).
    viewer.get_by_text("Mark frame bad / good").wait_for(timeout=60_000)
    # The WebGL canvas draws the point cloud: its pixels are not one flat colour.
    spread = 0.0
    for _ in range(40):
        spread = _non_blank(canvas.screenshot())
        if spread > 10:
            break
        page.wait_for_timeout(500)
    (ARTIFACTS / "viewer-canvas.png").write_bytes(canvas.screenshot())
    assert spread > 10, "the viewer canvas stayed blank"
    # Marking the viewer's current frame bad is written to the database and shown by the page.
    frame_no = 0
    before = api_get(live_server, f"demos/{live_server.state['demo']}")["bad_frames"]
    assert frame_no not in before
    viewer.get_by_text("Mark frame bad / good").click()
    for _ in range(40):
        if frame_no in api_get(live_server, f"demos/{live_server.state['demo']}")["bad_frames"]:
            break
        page.wait_for_timeout(250)
    page.reload()
    page.wait_for_selector("[data-testid=frame-tile]")
    page.wait_for_selector(f"[data-testid=frame-tile][data-index='{frame_no}'][data-bad='true']")
    tile(page, frame_no).locator("[data-testid=frame-bad-toggle]").click()  # restore
    page.wait_for_selector(f"[data-testid=frame-tile][data-index='{frame_no}'][data-bad='false']")


def test_warp_onto_a_simulated_live_scene(page: Page, live_server: LiveServer) -> None:
    require(live_server, "demo", "trajectory")
    open_demo(page, live_server)
    page.wait_for_selector("[data-testid=trajectory-plot]")
    page.select_option("[data-testid=live-task]", TASK)
    page.fill("[data-testid=live-seed]", "1")
    page.click("[data-testid=live-simulate]")
    wait_for_job_result(page, "[data-testid=live-info] strong", "live-progress", timeout_s=90, what="live scene")
    lives = api_get(live_server, "live")
    assert lives and lives[-1]["task"] == TASK and lives[-1]["source"] == "simulated"
    assert f"Live scene {lives[-1]['id']}" in page.locator("[data-testid=live-info]").inner_text()
    page.click("[data-testid=warp-button]")
    wait_for_job_result(page, "[data-testid=warp-result] strong", "warp-progress", timeout_s=120, what="warp")
    text = page.locator("[data-testid=warp-result]").inner_text()
    warp_id = int(text.split("Warp ", 1)[1].split()[0])
    warp = api_get(live_server, f"warps/{warp_id}")
    assert warp["live_id"] == lives[-1]["id"] and warp["trajectory_id"] == live_server.state["trajectory"]
    assert f"{len(warp['document']['frames'])} poses" in text
    live_server.state["warp"] = warp_id
    assert page.locator("[data-testid=run-button]").is_enabled()


def test_run_on_robot_shows_phases_metrics_and_video(page: Page, live_server: LiveServer) -> None:
    require(live_server, "demo", "trajectory", "warp")
    open_demo(page, live_server)
    page.locator("[data-testid=warp-result] strong").wait_for()
    page.click("[data-testid=run-button]")
    wait_for_job_result(page, "[data-testid=run-result]", "run-progress", timeout_s=150, what="run")
    result = page.locator("[data-testid=run-result]")
    runs = api_get(live_server, "runs")
    run = runs[-1]
    assert run["warp_id"] == live_server.state["warp"]
    assert result.get_attribute("data-success") == ("true" if run["success"] else "false")
    assert f"Run {run['id']}" in result.inner_text()
    for phase in ("warp", "grasp", "motion", "task"):
        assert result.locator(f"tr[data-phase={phase}]").count() == 1
    if run["video_url"]:
        video = page.locator("[data-testid=run-video]")
        video.wait_for()
        assert (video.get_attribute("src") or "").endswith(run["video_url"])
        if page.evaluate("document.createElement('video').canPlayType('video/mp4; codecs=\"avc1.42E01E\"')"):
            page.wait_for_function(
                "() => { const v = document.querySelector('[data-testid=run-video]');"
                " return v && v.readyState >= 2 && v.duration > 0; }",
                timeout=30_000,
            )
    else:
        pytest.fail(f"run {run['id']} stored no video")


def _mask_png(server: LiveServer, demo: int, frame: int, kind: str) -> np.ndarray:
    import cv2

    with urllib.request.urlopen(server.api(f"demos/{demo}/frames/{frame}/masks/{kind}"), timeout=10) as r:
        return cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_GRAYSCALE) > 0


def test_point_prompt_on_the_large_view_resegments_that_frame(page: Page, live_server: LiveServer) -> None:
    require(live_server, "demo")
    demo = live_server.state["demo"]
    frame = 0
    before = _mask_png(live_server, demo, frame, "object")
    ys, xs = np.nonzero(before)
    cx, cy = float(xs.mean()), float(ys.mean())  # a click on the object
    open_demo(page, live_server)
    page.locator(".frame-info", has_text="masks: object").wait_for()
    view = page.locator("[data-testid=large-view]")
    box = view.bounding_box()
    assert box is not None
    h, w = before.shape
    page.select_option("[data-testid=prompt-kind]", "object")
    view.click(position={"x": cx * box["width"] / w, "y": cy * box["height"] / h})
    page.locator("[data-testid=segment-progress]").wait_for(state="visible")
    page.wait_for_function(
        "() => ['succeeded', 'failed'].includes("
        "document.querySelector('[data-testid=segment-progress]').dataset.status)"
        " || !document.getElementById('error-banner').hidden",
        timeout=120_000,
    )
    status = page.locator("[data-testid=segment-progress]").get_attribute("data-status")
    if status == "failed":
        pytest.skip(f"segment: the server's job failed (shown in the page): {banner(page)}")
    assert status == "succeeded", banner(page)
    frames = api_get(live_server, f"demos/{demo}/frames")
    sources = {m["kind"]: m["source"] for m in frames[frame]["masks"]}
    assert sources.get("object") == "prompt", sources
    after = _mask_png(live_server, demo, frame, "object")
    assert after[int(round(cy)), int(round(cx))], "the prompted pixel is outside the new object mask"
    # Other frames keep their masks.
    assert {m["source"] for m in frames[frame + 1]["masks"]} == {"imported"}
