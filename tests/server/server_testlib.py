"""Helpers of the server tests: tiny episodes in every layout the core reads, built in ``tmp_path``; jobs
submitted and waited for through the API."""

from __future__ import annotations

import io
import json
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from fastapi.testclient import TestClient
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.services.jobs import create_job
from storage.models import Frame, JobKind, LiveScene, Trajectory, WarpResult

W, H, N = 32, 24, 4
K = {"fx": 30.0, "fy": 30.0, "cx": 15.5, "cy": 11.5}
TERMINAL = {"succeeded", "failed", "cancelled"}


def frames(n: int = N, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """rgb (n, H, W, 3) uint8, depth (n, H, W) float32 metres (mm-exact), object masks (n, H, W) bool."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 255, size=(n, H, W, 3), dtype=np.uint8)
    depth = (rng.integers(400, 1200, size=(n, H, W)) / 1000.0).astype(np.float32)
    masks = np.zeros((n, H, W), bool)
    for i in range(n):
        masks[i, 5 + i : 12 + i, 8:16] = True
    return rgb, depth, masks


def _png(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    assert cv2.imwrite(str(path), img)


@dataclass
class Episodes:
    root: Path

    def ditto(self, name: str = "ditto_ep", *, n: int = N, intrinsics: bool = True, depth_n: int | None = None) -> Path:
        """DITTO dataset layout: rgb/%05d.png, depth/%05d.npy (H, W, 1) metres, intrinsics.yaml, time_steps.yaml."""
        d = self.root / name
        rgb, depth, _ = frames(n)
        for i in range(n):
            _png(d / "rgb" / f"{i:05d}.png", rgb[i])
        (d / "depth").mkdir(parents=True, exist_ok=True)
        for i in range(n if depth_n is None else depth_n):
            np.save(d / "depth" / f"{i:05d}.npy", depth[i][..., None])
        if intrinsics:
            (d / "intrinsics.yaml").write_text("f_x: 30.0\nf_y: 30.0\nc_x: 15.5\nc_y: 11.5\n")
        (d / "time_steps.yaml").write_text("t_start: 1\nt_stop: 2\n")
        return d

    def ours(self, name: str = "ours_ep") -> Path:
        """Our masks/ layout (DITTO layout + masks/object/%05d.png)."""
        d = self.ditto(name)
        _, _, masks = frames()
        for i in range(N):
            _png(d / "masks" / "object" / f"{i:05d}.png", masks[i].astype(np.uint8) * 255)
        return d

    def generic(self, name: str = "generic_ep", *, depth_size: tuple[int, int] | None = None) -> Path:
        """Generic layout: rgb/%05d.png, depth/%05d.png 16-bit mm, intrinsics.json."""
        d = self.root / name
        rgb, depth, _ = frames()
        for i in range(N):
            _png(d / "rgb" / f"{i:05d}.png", rgb[i])
            mm = np.round(depth[i] * 1000).astype(np.uint16)
            if depth_size is not None:
                mm = cv2.resize(mm, depth_size, interpolation=cv2.INTER_NEAREST)
            _png(d / "depth" / f"{i:05d}.png", mm)
        (d / "intrinsics.json").write_text(json.dumps(K))
        return d

    def npz(self, name: str = "rec.npz", *, with_k: bool = True) -> Path:
        rgb, depth, masks = frames()
        arrays = {"rgb": rgb, "depth": depth, "mask_object": masks}
        if with_k:
            arrays["K"] = np.array([[K["fx"], 0, K["cx"]], [0, K["fy"], K["cy"]], [0, 0, 1.0]])
        p = self.root / name
        np.savez_compressed(p, **arrays)
        return p

    def zip(self, episode: Path, *, wrap: bool = True) -> bytes:
        """A .zip of an episode directory (inside a top-level folder when ``wrap``)."""
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            for p in sorted(episode.rglob("*")):
                if p.is_file():
                    arc = (Path(episode.name) / p.relative_to(episode)) if wrap else p.relative_to(episode)
                    zf.write(p, arc.as_posix())
        return buf.getvalue()


def upload(client: TestClient, name: str, data: bytes, ctype: str = "application/zip", path: str = "/api/v1/demos"):
    return client.post(path, files={"file": (name, data, ctype)})


class LiveServer:
    """The app on a real uvicorn server on a free loopback port, in a background thread."""

    def __init__(self, app: object) -> None:
        import threading

        import uvicorn

        self.config = uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="on")  # type: ignore[arg-type]
        self.server = uvicorn.Server(self.config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> str:
        import time

        self.thread.start()
        t0 = time.monotonic()
        while not self.server.started:
            if time.monotonic() - t0 > 20:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        port = self.server.servers[0].sockets[0].getsockname()[1]
        return f"http://127.0.0.1:{port}"

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=20)


def mask_png(mask: np.ndarray) -> bytes:
    """(H, W) bool mask -> 8-bit PNG bytes (255 inside), as a client PUTs it."""
    ok, buf = cv2.imencode(".png", mask.astype(np.uint8) * 255)
    assert ok
    return buf.tobytes()


def submit(client: TestClient, kind: JobKind = JobKind.SLEEP, **params: object) -> int:
    """Queue a job of ``kind`` with ``params`` on the app's backend (as a route would); its id."""
    state = client.app.state.ditto  # type: ignore[attr-defined]
    with state.db.write() as s:
        return create_job(s, backend=state.backend, kind=kind, params=dict(params)).id


def wait(client: TestClient, job_id: int, until: set[str] = TERMINAL, timeout: float = 60.0, poll: float = 0.1) -> dict:
    """Poll ``GET /jobs/{job_id}`` until its status is one of ``until``; the job's JSON (AssertionError after
    ``timeout`` s)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] in until:
            return job
        time.sleep(poll)
    raise AssertionError(f"job {job_id} did not reach {until}: {job}")


def add_warp(s: Session, demo_id: int) -> WarpResult:
    """A warp row (empty documents) of a trajectory of demo ``demo_id`` onto a simulated live scene that reuses the
    demo's first frame's blobs, added to ``s`` and flushed (its ``id`` and ``live_id`` are set)."""
    fr = s.scalars(select(Frame).where(Frame.demo_id == demo_id)).first()
    assert fr is not None
    traj = Trajectory(demo_id=demo_id, method="dis", document={})
    live = LiveScene(
        name="sim", source="simulated", task="coke_tray", seed=1, num_frames=1, rgb_sha=fr.rgb_sha,
        depth_sha=fr.depth_sha, thumb_sha=fr.thumb_sha, width=W, height=H, **K,
    )  # fmt: skip
    s.add_all([traj, live])
    s.flush()
    warp = WarpResult(trajectory_id=traj.id, live_id=live.id, method="xfeat", document={})
    s.add(warp)
    s.flush()
    return warp
