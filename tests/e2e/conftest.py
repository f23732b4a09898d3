"""Fixtures for the browser tests: a real ``ditto serve`` (uvicorn, embedded job pool, viser viewer) on
free loopback ports with a temporary data dir, a rendered demonstration to upload, and Debian's
Chromium driven by Playwright. Every page records console errors (a test fails on any it did not
expect) and leaves a screenshot in ``test-artifacts/``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 1280, "height": 800}
TASK = "coke_tray"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LiveServer:
    url: str
    viewer_url: str
    data_dir: Path
    log: Path
    state: dict[str, object] = field(default_factory=dict)  # ids made by earlier tests (demo, trajectory, ...)

    def api(self, path: str) -> str:
        return f"{self.url}/api/v1/{path.lstrip('/')}"


@contextlib.contextmanager
def serve(
    tmp: Path, *, extra_env: dict[str, str] | None = None, log_name: str = "e2e-serve.log"
) -> Iterator[LiveServer]:
    """Run ``ditto serve`` on free loopback ports with the data dir ``tmp/data`` until the block ends."""
    pytest.importorskip("playwright")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is missing (scripts/setup.sh installs Debian's chromium)")
    data = tmp / "data"
    port, vport = free_port(), free_port()
    log = tmp / "serve.log"
    env = {
        **os.environ,
        "DITTO_VIEWER_PORT": str(vport),
        "DITTO_WORKERS": "1",
        "DITTO_BLOB_FSYNC": "0",
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
        "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ['PYTHONPATH']}" if os.environ.get("PYTHONPATH") else str(ROOT),
    }
    env.pop("DITTO_API_TOKEN", None)
    env.update(extra_env or {})
    cmd = [sys.executable, "-m", "ditto_core.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    cmd += ["--data-dir", str(data), "--no-sample"]
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            with urllib.request.urlopen(f"{url}/healthz", timeout=2) as r:
                if r.status == 200:
                    break
        except OSError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"ditto serve did not come up:\n{log.read_text(errors='replace')[-3000:]}")
        time.sleep(0.3)
    try:
        yield LiveServer(url=url, viewer_url=f"http://127.0.0.1:{vport}", data_dir=data, log=log)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        ARTIFACTS.mkdir(exist_ok=True)
        shutil.copy(log, ARTIFACTS / log_name)


@pytest.fixture(scope="session")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with serve(tmp_path_factory.mktemp("e2e")) as server:
        yield server


@pytest.fixture(scope="session")
def demo_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A rendered DITTO-Sim demonstration (320x240, with its masks) zipped in our ``masks/`` layout,
    depth as 16-bit millimetre PNGs (what a user exports from an RGB-D camera)."""
    import cv2

    from ditto_core.bench.make import make_episode

    tmp = tmp_path_factory.mktemp("demo")
    ep = make_episode(tmp / "ep", TASK, seed=0, resolution=(320, 240), write_masks=True)
    out = tmp / f"{TASK}_demo.zip"
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name in ("intrinsics.yaml", "time_steps.yaml"):
            if (ep / name).is_file():
                z.write(ep / name, f"episode/{name}")
        for p in sorted((ep / "rgb").glob("*.png")):
            z.write(p, f"episode/rgb/{p.name}", compress_type=zipfile.ZIP_STORED)
        for p in sorted((ep / "depth").glob("*.npy")):
            d = np.load(p, allow_pickle=False).astype(np.float64)
            d = d.reshape(d.shape[0], d.shape[1])
            mm = np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0).astype(np.uint16)
            ok, buf = cv2.imencode(".png", mm)
            assert ok
            z.writestr(f"episode/depth/{p.stem}.png", buf.tobytes(), compress_type=zipfile.ZIP_STORED)
        for kind in ("object", "secondary", "hand"):
            for p in sorted((ep / "masks" / kind).glob("*.png")):
                z.write(p, f"episode/masks/{kind}/{p.name}", compress_type=zipfile.ZIP_STORED)
    return out


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


class ConsoleLog:
    """Console errors and uncaught exceptions of a page; ``allow`` lists substrings a test expects."""

    def __init__(self) -> None:
        self.errors: list[str] = []
        self.allow: list[str] = []

    def unexpected(self) -> list[str]:
        return [e for e in self.errors if not any(a in e for a in self.allow)]


@pytest.fixture
def console() -> ConsoleLog:
    return ConsoleLog()


@pytest.fixture
def page(browser: object, console: ConsoleLog, request: pytest.FixtureRequest) -> Iterator[object]:
    ctx = browser.new_context(viewport=VIEWPORT)  # type: ignore[attr-defined]
    pg = ctx.new_page()
    pg.set_default_timeout(30_000)
    pg.on("console", lambda m: console.errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
    pg.on("pageerror", lambda e: console.errors.append(f"pageerror: {e}"))
    try:
        yield pg
    finally:
        ARTIFACTS.mkdir(exist_ok=True)
        # A crashed page still lets the test report its own failure.
        with contextlib.suppress(Exception):
            pg.screenshot(path=str(ARTIFACTS / f"{request.node.name}.png"), full_page=True)
        ctx.close()
    bad = console.unexpected()
    assert not bad, "console errors:\n" + "\n".join(bad)
