"""The web UI in a real browser against a real server: upload, bad frames, extraction, the 3D viewer,
warp onto a simulated live scene, run on the simulated Panda, and a refused upload.

The tests run in file order and share one server (``live_server.state`` carries the ids). A flow whose
server-side job fails (a pipeline error, shown in the page's error banner) fails with that message,
as does anything else that goes wrong in the page; a flow that needs an earlier flow's result is
skipped only when that earlier test already failed.
"""

from __future__ import annotations

import json
import re
import urllib.error
import urllib.request
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from .conftest import ARTIFACTS, TASK, ConsoleLog, LiveServer

# The simulated live scene number (render_live_scene keeps live scenes apart from the demos' scenes).
LIVE_SEED = 1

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
    """Wait until ``ok_selector`` appears or the error banner opens; fail with the page's message otherwise."""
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
        pytest.fail(f"{what}: the server's job failed (shown in the page): {msg}")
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
    live_server.state["t_start"] = demo["t_start"]
    live_server.state["t_stop"] = demo["t_stop"]
    # The demo page shows one tile per frame, with mask overlays available.
    row.locator("a").click()
    page.wait_for_selector("[data-testid=frame-tile]")
    assert page.locator("[data-testid=frame-tile]").count() == demo["num_frames"]
    page.locator(".frame-info", has_text="masks: object").wait_for()
    # Usable at 1280x800: no horizontal scrolling, the large view, strip and Extract in the first screen.
    assert page.evaluate("document.documentElement.scrollWidth") <= 1280
    for testid in ("large-view", "frame-strip", "extract-button"):
        box = page.locator(f"[data-testid={testid}]").bounding_box()
        assert box is not None and box["y"] < 800 and box["x"] + box["width"] <= 1280, (testid, box)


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
    n_rows = len(api_get(live_server, "demos"))
    page.wait_for_function("n => document.querySelectorAll('[data-testid=demo-row]').length === n", arg=n_rows)
    page.set_input_files("[data-testid=demo-upload]", str(bad))
    page.locator("[data-testid=error-banner]").wait_for(state="visible")
    assert banner(page) == expected
    assert page.locator("[data-testid=demo-row]").count() == n_rows
    assert len(api_get(live_server, "demos")) == n_rows


def test_mark_frames_bad_by_click_and_keyboard_persists_after_reload(page: Page, live_server: LiveServer) -> None:
    require(live_server, "demo")
    open_demo(page, live_server)
    # Click the toggle of frame 20 (inside t_start..t_stop, so extraction must skip it).
    tile(page, 20).locator("[data-testid=frame-bad-toggle]").click()
    page.wait_for_selector("[data-testid=frame-tile][data-index='20'][data-bad='true']")
    # Keyboard: select frame 22 with the arrows, mark it with `b`.
    tile(page, 21).click()
    page.keyboard.press("ArrowRight")
    assert tile(page, 22).get_attribute("aria-selected") == "true"
    page.keyboard.press("b")
    page.wait_for_selector("[data-testid=frame-tile][data-index='22'][data-bad='true']")
    page.keyboard.press("ArrowLeft")
    assert tile(page, 21).get_attribute("aria-selected") == "true"
    assert api_get(live_server, f"demos/{live_server.state['demo']}")["bad_frames"] == [20, 22]
    page.reload()
    page.wait_for_selector("[data-testid=frame-tile]")
    page.wait_for_selector("[data-testid=frame-tile][data-index='22'][data-bad='true']")
    assert tile(page, 20).get_attribute("data-bad") == "true"
    assert page.locator("[data-testid=frame-tile][data-bad='true']").count() == 2
    # And back: frame 22 good again (keyboard on the selected frame), frame 20 stays bad.
    tile(page, 22).click()
    page.keyboard.press("b")
    page.wait_for_selector("[data-testid=frame-tile][data-index='22'][data-bad='false']")
    assert api_get(live_server, f"demos/{live_server.state['demo']}")["bad_frames"] == [20]
    # t_start / t_stop are editable and persist.
    page.fill("[data-testid=t-start]", "13")
    page.click("[data-testid=save-times]")
    page.locator("[data-testid=save-times]", has_text="Saved").wait_for()
    assert api_get(live_server, f"demos/{live_server.state['demo']}")["t_start"] == 13
    page.fill("[data-testid=t-start]", str(live_server.state["t_start"]))
    page.click("[data-testid=save-times]")
    page.locator("[data-testid=save-times]", has_text="Saved").wait_for()
    page.reload()
    page.wait_for_selector("[data-testid=frame-tile]")
    assert page.input_value("[data-testid=t-start]") == str(live_server.state["t_start"])


def test_extract_shows_progress_plot_and_step_metrics(page: Page, live_server: LiveServer) -> None:
    require(live_server, "demo")
    open_demo(page, live_server)
    # A refused option fails the job; the page shows the job's own error text.
    page.fill("[data-testid=extract-frames]", "1")
    page.click("[data-testid=extract-button]")
    page.locator("[data-testid=error-banner]").wait_for(state="visible", timeout=60_000)
    assert page.locator("[data-testid=job-progress]").get_attribute("data-status") == "failed"
    jobs = api_get(live_server, "jobs")
    failed = next(j for j in jobs if j["kind"] == "extract" and j["status"] == "failed")
    assert banner(page) == failed["error"] and "frames" in failed["error"]
    # The rendered demo moves fast: sample every frame of the grasp (as `ditto sim` does), whole images.
    n_sample = live_server.state["t_stop"] - live_server.state["t_start"] + 1  # type: ignore[operator]
    page.fill("[data-testid=extract-frames]", str(n_sample))
    page.uncheck("[data-testid=extract-masked]")
    page.click("[data-testid=extract-button]")
    page.wait_for_function("() => document.getElementById('error-banner').hidden")
    wait_for_job_result(page, "[data-testid=trajectory-plot]", "job-progress", timeout_s=120, what="extract")
    assert page.locator("[data-testid=job-progress]").get_attribute("data-status") == "succeeded"
    trajs = api_get(live_server, f"demos/{live_server.state['demo']}/trajectories")
    doc = trajs[-1]["document"]
    live_server.state["trajectory"] = trajs[-1]["id"]
    n = len(doc["frames"])
    assert 20 not in doc["frames"], "the bad frame was sampled"
    assert doc["bad_frames"] == [20]
    plot = page.locator("[data-testid=trajectory-plot]")
    # Three translation and four rotation series, one point per sampled frame.
    assert plot.locator("polyline").count() == 7
    pts = plot.locator("polyline.series-x").get_attribute("points") or ""
    assert len(pts.split()) == n
    assert page.locator("[data-testid=traj-step]").count() == n - 1
    # Sampled frames are highlighted in the strip, the others are not.
    classes = page.eval_on_selector_all(
        "[data-testid=frame-tile]", "els => els.map(e => [Number(e.dataset.index), e.classList.contains('sampled')])"
    )
    assert sorted(i for i, sampled in classes if sampled) == sorted(doc["frames"])
    weak = [i for i, st in enumerate(doc["steps"]) if st["weak"]]
    assert page.locator("[data-testid=traj-step].weak").count() == len(weak)
    if weak:
        assert "weak step" in (page.locator("[data-testid=traj-warnings]").text_content() or "")
    # A click on the plot selects that sampled frame in the large view and the strip.
    f = doc["frames"][5]
    plot.locator(f"rect.frame-hit[data-frame='{f}']").click()
    page.wait_for_selector(f"[data-testid=frame-tile][data-index='{f}'][aria-selected='true']")
    page.locator(".frame-info", has_text=f"Frame {f} ").wait_for()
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
    frame_el.scroll_into_view_if_needed()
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
    # The demo's latest trajectory is shown (the viewer reloads its lists when a browser connects).
    if "trajectory" in live_server.state:
        viewer.get_by_text("sampled frames").first.wait_for(timeout=30_000)
    # Marking the viewer's current frame bad is written to the database and shown by the page.
    status = viewer.get_by_text(re.compile(r"Frame \d+ / \d+")).first
    status.wait_for()
    m = re.search(r"Frame (\d+) / \d+", status.inner_text())
    assert m, status.inner_text()
    frame_no = int(m.group(1))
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
    assert api_get(live_server, f"demos/{live_server.state['demo']}")["bad_frames"] == before


def test_warp_onto_a_simulated_live_scene(page: Page, live_server: LiveServer, tmp_path: Path) -> None:
    require(live_server, "demo", "trajectory")
    open_demo(page, live_server)
    page.wait_for_selector("[data-testid=trajectory-plot]")
    # Uploading a live observation (here: the demo's first frame as an .npz) shows it as the live scene.
    obs = _observation_npz(live_server, tmp_path / "observation.npz")
    page.set_input_files("[data-testid=live-upload]", str(obs))
    page.locator("[data-testid=live-info]", has_text="upload").wait_for(timeout=60_000)
    uploaded = api_get(live_server, "live")[-1]
    assert (
        uploaded["source"] == "upload"
        and f"Live scene {uploaded['id']}" in page.locator("[data-testid=live-info]").inner_text()
    )
    # A warp onto the uploaded observation works, but the robot runs in simulation: Run stays disabled.
    page.select_option("[data-testid=warp-method]", "xfeat")
    page.fill("[data-testid=warp-min-inliers]", "6")
    page.click("[data-testid=warp-button]")
    wait_for_job_result(page, "[data-testid=warp-result] strong", "warp-progress", timeout_s=120, what="warp")
    run_btn = page.locator("[data-testid=run-button]")
    assert run_btn.is_disabled() and "simulated scene" in (run_btn.get_attribute("title") or "")
    first_warp = page.locator("[data-testid=warp-result] strong").inner_text()
    # A simulated scene of the task (a seed far from the demo's scene); the choices are the server's tasks.
    tasks = [t["name"] for t in api_get(live_server, "tasks")]
    page.wait_for_function(
        "(n) => document.querySelectorAll('[data-testid=live-task] option').length === n", arg=len(tasks)
    )
    assert page.locator("[data-testid=live-task] option").all_inner_texts() == tasks
    page.select_option("[data-testid=live-task]", TASK)
    page.fill("[data-testid=live-seed]", str(LIVE_SEED))
    page.click("[data-testid=live-simulate]")
    page.locator("[data-testid=live-info]", has_text="simulated").wait_for(timeout=90_000)
    lives = api_get(live_server, "live")
    assert lives and lives[-1]["task"] == TASK and lives[-1]["source"] == "simulated"
    assert f"Live scene {lives[-1]['id']}" in page.locator("[data-testid=live-info]").inner_text()
    # 320x240 images give few matches: accept 6 inliers (the default is 12).
    page.select_option("[data-testid=warp-method]", "xfeat")
    page.fill("[data-testid=warp-min-inliers]", "6")
    page.click("[data-testid=warp-button]")
    page.wait_for_function(
        "old => document.querySelector('[data-testid=warp-result] strong')?.textContent !== old"
        " || !document.getElementById('error-banner').hidden",
        arg=first_warp,
        timeout=120_000,
    )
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
    # A new browser context: the page is told (as the warp test's page remembered it) which warp to use.
    demo, warp = live_server.state["demo"], live_server.state["warp"]
    page.add_init_script(f"localStorage.setItem('ditto.demo.{demo}.warp', '{warp}')")
    open_demo(page, live_server)
    page.locator("[data-testid=warp-result] strong", has_text=f"Warp {warp}").wait_for()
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
    # After a reload the run is shown again (found through the API, not only this browser's memory).
    page.evaluate("localStorage.clear()")
    page.reload()
    page.locator("[data-testid=run-result]", has_text=f"Run {run['id']}").wait_for()


def _observation_npz(server: LiveServer, path: Path) -> Path:
    """An RGB-D observation (.npz: rgb, depth in mm, K) made from the demo's frame 0 through the API."""
    import cv2

    demo = api_get(server, f"demos/{server.state['demo']}")
    with urllib.request.urlopen(server.api(f"demos/{demo['id']}/frames/0/rgb"), timeout=10) as r:
        rgb = cv2.cvtColor(cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    with urllib.request.urlopen(server.api(f"demos/{demo['id']}/frames/0/depth"), timeout=10) as r:
        depth = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_UNCHANGED)
    k = demo["intrinsics"]
    K = np.array([[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1.0]])
    np.savez_compressed(path, rgb=rgb[None], depth=depth[None].astype(np.uint16), K=K)
    return path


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
        pytest.fail(f"segment: the server's job failed (shown in the page): {banner(page)}")
    assert status == "succeeded", banner(page)
    frames = api_get(live_server, f"demos/{demo}/frames")
    sources = {m["kind"]: m["source"] for m in frames[frame]["masks"]}
    assert sources.get("object") == "prompt", sources
    after = _mask_png(live_server, demo, frame, "object")
    assert after[int(round(cy)), int(round(cx))], "the prompted pixel is outside the new object mask"
    # Other frames keep their masks.
    assert {m["source"] for m in frames[frame + 1]["masks"]} == {"imported"}


def test_a_click_on_the_large_views_last_pixel_is_a_prompt_on_the_image(page: Page, live_server: LiveServer) -> None:
    """The view's outer edge maps to the last pixel (w - 1, h - 1): the server accepts it (it refuses
    points off the image with 422, which the page would show in its error banner)."""
    require(live_server, "demo")
    demo = live_server.state["demo"]
    frame = 1
    open_demo(page, live_server)
    page.locator(".frame-info", has_text="masks:").wait_for()
    tile(page, frame).click()
    page.select_option("[data-testid=prompt-kind]", "object")
    # A right-click (negative prompt) exactly on the bottom-right corner of the view.
    page.locator("[data-testid=large-view]").evaluate(
        "(el) => { const r = el.getBoundingClientRect();"
        " el.dispatchEvent(new MouseEvent('contextmenu', {clientX: r.right, clientY: r.bottom, bubbles: true,"
        " cancelable: true})); }"
    )
    page.wait_for_function(
        "() => ['succeeded', 'failed'].includes("
        "document.querySelector('[data-testid=segment-progress]').dataset.status)"
        " || !document.getElementById('error-banner').hidden",
        timeout=120_000,
    )
    assert page.locator("#error-banner").is_hidden(), banner(page)
    job = api_get(live_server, "jobs?kind=segment")[0]  # newest first
    assert job["status"] == "succeeded", job
    h, w = _mask_png(live_server, demo, frame, "object").shape
    (point,) = job["params"]["points"]
    assert (point["frame"], point["x"], point["y"], point["positive"]) == (frame, w - 1, h - 1, False)


def test_with_an_api_token_the_page_asks_for_it_and_then_works(
    page: Page, console: ConsoleLog, demo_zip: Path, tmp_path: Path
) -> None:
    from .conftest import serve

    token = "e2e-secret-token"
    with serve(tmp_path, extra_env={"DITTO_API_TOKEN": token}, log_name="e2e-serve-token.log") as server:
        req = urllib.request.Request(server.api("demos"), headers={"Authorization": f"Bearer {token}"})
        with urllib.request.urlopen(req, timeout=10) as r:
            assert json.loads(r.read()) == []
        console.allow.append("status of 401")  # the first requests, before the token is given
        page.goto(server.url + "/")
        page.locator("[data-testid=error-banner]").wait_for(state="visible")
        assert "bearer token" in banner(page)
        page.once("dialog", lambda d: d.accept(token))
        page.click("#token-button")
        page.wait_for_function("() => document.getElementById('error-banner').hidden")
        page.locator("#viewer-link").wait_for()  # GET /viewer needs the token too
        assert page.get_attribute("#viewer-link", "href") == server.viewer_url
        # Upload with the token (XHR sends the header), then the demo page loads its images as blobs.
        page.set_input_files("[data-testid=demo-upload]", str(demo_zip))
        row = page.locator("[data-testid=demo-row]", has_text=demo_zip.stem)
        row.wait_for(timeout=60_000)
        row.locator("a").click()
        page.locator(".frame-info", has_text="masks: object").wait_for()
        assert banner(page) == ""
        drawn = page.eval_on_selector(
            "[data-testid=large-view]",
            "c => { const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
            " let s = 0; for (let i = 0; i < d.length; i += 4) s += d[i]; return s / (d.length / 4); }",
        )
        assert drawn > 10, "the large view stayed black"
        # Leave the page before this server stops (the page fixture outlives it).
        page.screenshot(path=str(ARTIFACTS / "token-demo-page.png"))
        page.goto("about:blank")
