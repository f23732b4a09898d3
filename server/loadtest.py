"""Load test of a real ``ditto serve`` on loopback (bounded in requests and time).

    python -m server.loadtest [--clients 20] [--requests 40] [--frames 300] [--repeats 3] [--wrk] [--json out.json]

Measures, against a fresh server process in a temporary data directory:

1. the upload of a ``--frames``-frame 640x480 demonstration (generic layout .zip, streamed): wall time and
   the API process's peak resident memory above idle (sampled every 10 ms and from ``VmHWM``);
2. latency (p50/p95/p99) of ``GET /api/v1/demos/{id}`` and of frame thumbnails with ``--clients``
   concurrent keep-alive clients, each making ``--requests`` requests of each kind, ``--repeats`` times
   (medians reported), with the server's CPU time per request and the load average; with ``--wrk`` also
   ``wrk -t2 -c<clients> -d<wrk-seconds>s --latency`` against each endpoint (``--repeats`` times);
3. extraction of the same synthetic episode through the API (POST .../extract until the job is done, cold
   and warm worker) against ``ditto extract`` (a fresh process, as a user runs it) and the bare core call.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import random
import re
import resource
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import zipfile
from pathlib import Path
from typing import Any

import httpx
import numpy as np

__all__ = ["main"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rss_kb(pid: int, key: str = "VmRSS") -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    return 0


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _percentiles(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs) * 1000.0
    return {
        "n": len(xs),
        "p50_ms": float(np.percentile(a, 50)),
        "p95_ms": float(np.percentile(a, 95)),
        "p99_ms": float(np.percentile(a, 99)),
        "mean_ms": float(a.mean()),
    }


def make_generic_zip(path: Path, *, frames: int, width: int = 640, height: int = 480) -> int:
    """A generic-layout episode (rgb/%05d.png, depth/%05d.png in mm, intrinsics.json) as a .zip; returns its size."""
    import cv2

    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 24, size=(height, width, 3), dtype=np.uint8)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr(
            "episode/intrinsics.json",
            json.dumps({"fx": 600.0, "fy": 600.0, "cx": width / 2 - 0.5, "cy": height / 2 - 0.5}),
        )
        for i in range(frames):
            phase = i / max(frames, 1) * 6.28
            base = np.stack(
                [
                    127 + 100 * np.sin(xx / 37.0 + phase),
                    127 + 100 * np.cos(yy / 29.0 - phase),
                    127 + 100 * np.sin((xx + yy) / 53.0),
                ],
                axis=-1,
            ).astype(np.uint8)
            rgb = np.asarray(cv2.add(base, noise), dtype=np.uint8)
            depth = (700 + 150 * np.sin(xx / 80.0 + phase) + yy * 0.3).astype(np.uint16)
            ok1, b1 = cv2.imencode(".png", rgb[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 1])
            ok2, b2 = cv2.imencode(".png", depth, [cv2.IMWRITE_PNG_COMPRESSION, 1])
            assert ok1 and ok2
            zf.writestr(f"episode/rgb/{i:05d}.png", b1.tobytes())
            zf.writestr(f"episode/depth/{i:05d}.png", b2.tobytes())
    return path.stat().st_size


class _Server:
    def __init__(self, data_dir: Path, port: int, *, workers: int = 1) -> None:
        env = {**os.environ, "DITTO_WORKERS": str(workers), "PYTHONUNBUFFERED": "1"}
        self.log = open(data_dir.parent / "server.log", "wb")  # noqa: SIM115 (closed in stop)
        cmd = [sys.executable, "-m", "ditto_core.cli", "serve", "--port", str(port), "--data-dir", str(data_dir)]
        self.proc = subprocess.Popen(
            [*cmd, "--no-viewer", "--no-sample"], env=env, stdout=self.log, stderr=subprocess.STDOUT
        )
        self.base = f"http://127.0.0.1:{port}"
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            try:
                if httpx.get(self.base + "/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.2)
        raise RuntimeError("server did not start; see server.log")

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


def measure_upload(srv: _Server, archive: Path) -> dict[str, Any]:
    pid = srv.proc.pid
    time.sleep(1.0)
    idle = _rss_kb(pid)
    peak = [idle]
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            peak[0] = max(peak[0], _rss_kb(pid))
            time.sleep(0.01)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    t0 = time.perf_counter()
    with open(archive, "rb") as f:
        r = httpx.post(srv.base + "/api/v1/demos", files={"file": ("episode.zip", f, "application/zip")}, timeout=600)
    wall = time.perf_counter() - t0
    stop.set()
    th.join()
    r.raise_for_status()
    hwm = _rss_kb(pid, "VmHWM")
    return {
        "demo_id": r.json()["id"],
        "frames": r.json()["num_frames"],
        "archive_mb": archive.stat().st_size / 1e6,
        "wall_s": wall,
        "idle_rss_mb": idle / 1024,
        "peak_rss_above_idle_mb": (peak[0] - idle) / 1024,
        "vmhwm_above_idle_mb": (hwm - idle) / 1024,
    }


def measure_latency(
    base: str, demo_id: int, frames: int, *, clients: int, requests: int, limit_s: float, pid: int | None = None
) -> dict[str, Any]:
    lat: dict[str, list[float]] = {"demo": [], "thumbnail": []}
    errors: list[str] = []
    lock = threading.Lock()
    deadline = time.monotonic() + limit_s
    barrier = threading.Barrier(clients)

    host, port = base.removeprefix("http://").split(":")

    def client(k: int) -> None:
        # http.client: a keep-alive connection per client with little client-side CPU (httpx costs
        # ~1 ms per request in Python, which on a 2-core machine would be measured as server latency).
        rng = random.Random(k)
        local: dict[str, list[float]] = {"demo": [], "thumbnail": []}
        conn = http.client.HTTPConnection(host, int(port), timeout=30)
        conn.request("GET", "/healthz")
        conn.getresponse().read()
        barrier.wait()
        for _ in range(requests):
            if time.monotonic() > deadline:
                break
            for kind, url in (
                ("demo", f"/api/v1/demos/{demo_id}"),
                ("thumbnail", f"/api/v1/demos/{demo_id}/frames/{rng.randrange(frames)}/thumbnail"),
            ):
                t0 = time.perf_counter()
                conn.request("GET", url)
                resp = conn.getresponse()
                resp.read()
                dt = time.perf_counter() - t0
                if resp.status != 200:
                    errors.append(f"{url}: {resp.status}")
                local[kind].append(dt)
        conn.close()
        with lock:
            for kind in lat:
                lat[kind].extend(local[kind])

    cpu0 = _cpu_s(pid) if pid else 0.0
    t0 = time.perf_counter()
    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    total = sum(len(v) for v in lat.values())
    out: dict[str, Any] = {
        "clients": clients,
        "errors": len(errors),
        "requests": total,
        "throughput_rps": total / wall,
        **{kind: _percentiles(v) for kind, v in lat.items() if v},
        "loadavg_1min": os.getloadavg()[0],
    }
    if pid:  # includes the connection set-up; the load-independent cost of a request
        out["server_cpu_ms_per_request"] = (_cpu_s(pid) - cpu0) * 1000.0 / max(total + clients, 1)
    return out


def _median_of(runs: list[dict[str, Any]], keys: list[str]) -> dict[str, Any]:
    """Median over ``runs`` of each (possibly nested, dotted) numeric key."""

    def get(d: dict[str, Any], key: str) -> Any:
        for part in key.split("."):
            d = d.get(part, {}) if isinstance(d, dict) else {}
        return d

    out: dict[str, Any] = {}
    for k in keys:
        vals = [v for v in (get(r, k) for r in runs) if isinstance(v, int | float)]
        if vals:
            out[k] = statistics.median(vals)
    return out


_WRK_UNIT = {"us": 1e-3, "ms": 1.0, "s": 1e3}


def parse_wrk(text: str) -> dict[str, Any]:
    """Percentiles (ms), requests/s and errors from ``wrk --latency`` output."""
    pct = {
        f"p{m.group(1)}_ms": float(m.group(2)) * _WRK_UNIT[m.group(3)]
        for m in re.finditer(r"^\s+(50|75|90|99)%\s+([\d.]+)(us|ms|s)\s*$", text, re.M)
    }
    rps = re.search(r"Requests/sec:\s+([\d.]+)", text)
    n = re.search(r"(\d+) requests in", text)
    non2xx = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", text)
    sock = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", text)
    return {
        **pct,
        "throughput_rps": float(rps.group(1)) if rps else None,
        "requests": int(n.group(1)) if n else None,
        "errors": (int(non2xx.group(1)) if non2xx else 0) + (sum(int(g) for g in sock.groups()) if sock else 0),
    }


_WRK_LUA = """
done = function(summary, latency, requests)
  for _, p in pairs({50, 90, 95, 99}) do
    io.write(string.format("ditto-pct %d %d\\n", p, latency:percentile(p)))
  end
end
"""


def measure_wrk(
    base: str, path: str, *, clients: int, seconds: int, work: Path, pid: int | None = None
) -> dict[str, Any]:
    """``wrk -t2 -c<clients> -d<seconds>s --latency`` against one URL (wrk shares the machine's cores).

    A small Lua ``done`` hook prints the exact p50/p90/p95/p99 (microseconds), which ``--latency`` alone
    does not give for p95.
    """
    lua = work / "percentiles.lua"
    lua.write_text(_WRK_LUA)
    cpu0 = _cpu_s(pid) if pid else 0.0
    cmd = ["wrk", "-t2", f"-c{clients}", f"-d{seconds}s", "--latency", base + path]
    res = subprocess.run([*cmd, "-s", str(lua)], capture_output=True, text=True, timeout=seconds + 60, check=True)
    out = {"command": " ".join(cmd), **parse_wrk(res.stdout), "loadavg_1min": os.getloadavg()[0]}
    for m in re.finditer(r"^ditto-pct (\d+) (\d+)$", res.stdout, re.M):
        out[f"p{m.group(1)}_ms"] = int(m.group(2)) / 1000.0
    if pid and out["requests"]:
        out["server_cpu_ms_per_request"] = (_cpu_s(pid) - cpu0) * 1000.0 / out["requests"]
    return out


def measure_extraction(base: str, work: Path, *, repeats: int = 3) -> dict[str, Any]:
    from ditto_core.io import load_recording, save_npz
    from ditto_core.synthetic import SyntheticConfig, make_sequence
    from ditto_core.trajectory import extract_trajectory

    npz = work / "synthetic.npz"
    save_npz(npz, make_sequence(SyntheticConfig(seed=0)).recording)  # 640x480, 40 frames
    with open(npz, "rb") as f:
        r = httpx.post(base + "/api/v1/demos", files={"file": ("synthetic.npz", f)}, timeout=300)
    if r.status_code != 201:
        raise RuntimeError(f"upload of the synthetic episode failed: {r.status_code} {r.text}")
    demo = r.json()

    workers: dict[int, float] = {}  # worker pid -> its CPU seconds so far (a worker runs one job at a time)

    def via_api() -> tuple[float, float]:
        before = {pid: _cpu_s(pid) for pid in workers}
        t0 = time.perf_counter()
        job = httpx.post(f"{base}/api/v1/demos/{demo['id']}/extract", json={}, timeout=30).json()
        while job["status"] not in ("succeeded", "failed", "cancelled"):
            time.sleep(0.02)
            job = httpx.get(f"{base}/api/v1/jobs/{job['id']}", timeout=30).json()
        wall = time.perf_counter() - t0
        if job["status"] != "succeeded":
            raise RuntimeError(f"extract job {job['status']}: {job['error']}")
        pid = int(job["worker"].rsplit(":", 1)[1])
        now = _cpu_s(pid)
        cpu = now - before.get(pid, 0.0)
        workers[pid] = now
        return wall, cpu

    def via_cli() -> tuple[float, float]:
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "ditto_core.cli", "extract", str(npz), "-o", str(work / "traj.json"), "-q"],
            check=True,
            capture_output=True,
        )
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        return wall, r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime

    def in_process() -> tuple[float, float]:
        rec = load_recording(npz)
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        t0 = time.perf_counter()
        extract_trajectory(rec)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        return wall, r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime

    api_cold = via_api()[0]  # includes the worker's first imports
    # Interleaved, so that the (shared, noisy) machine load hits all three alike. CPU seconds are the
    # load-independent cost: a starved process waits longer but does not compute more.
    runs: dict[str, list[tuple[float, float]]] = {"api": [], "cli": [], "core": []}
    for _ in range(repeats):
        runs["api"].append(via_api())
        runs["cli"].append(via_cli())
        runs["core"].append(in_process())
    wall = {k: statistics.median(w for w, _ in v) for k, v in runs.items()}
    cpu = {k: statistics.median(c for _, c in v) for k, v in runs.items()}
    return {
        "episode": "ditto_core.synthetic 640x480, 40 frames, 11 sampled",
        "api_cold_wall_s": api_cold,
        "wall_median_s": wall,
        "cpu_median_s": cpu,
        "api_vs_cli_wall": wall["api"] / wall["cli"] - 1.0,
        "api_vs_core_wall": wall["api"] / wall["core"] - 1.0,
        "api_vs_cli_cpu": cpu["api"] / cpu["cli"] - 1.0,
        "api_vs_core_cpu": cpu["api"] / cpu["core"] - 1.0,
        "runs": runs,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m server.loadtest", description=__doc__.split("\n\n")[0])
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--requests", type=int, default=40, help="requests of each kind per client")
    ap.add_argument("--frames", type=int, default=300, help="frames of the uploaded 640x480 demonstration")
    ap.add_argument("--time-limit", type=float, default=120.0, help="seconds for one latency repeat at most")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of the latency measurement (medians reported)")
    ap.add_argument("--wrk", action="store_true", help="also measure with wrk (must be on PATH)")
    ap.add_argument("--wrk-seconds", type=int, default=10)
    ap.add_argument("--skip-extract", action="store_true")
    ap.add_argument("--only-extract", action="store_true", help="skip the upload and latency phases")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)

    work = Path(tempfile.mkdtemp(prefix="ditto-loadtest-"))
    archive = work / "episode.zip"
    if not args.only_extract:
        size = make_generic_zip(archive, frames=args.frames)
        print(f"[loadtest] {args.frames}-frame 640x480 archive: {size / 1e6:.1f} MB", flush=True)
    srv = _Server(work / "data", _free_port())
    results: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "loadavg_start": os.getloadavg()}}
    try:
        if not args.only_extract:
            results["upload"] = up = measure_upload(srv, archive)
            print(f"[loadtest] upload: {json.dumps(up)}", flush=True)
            n, limit, did = up["frames"], args.time_limit, up["demo_id"]
            runs = []
            for rep in range(max(1, args.repeats)):
                lat = measure_latency(
                    srv.base, did, n, clients=args.clients, requests=args.requests, limit_s=limit, pid=srv.proc.pid
                )
                print(f"[loadtest] latency, repeat {rep + 1}: {json.dumps(lat)}", flush=True)
                runs.append(lat)
            keys = ["throughput_rps", "server_cpu_ms_per_request", "loadavg_1min", "errors"] + [
                f"{kind}.{p}" for kind in ("demo", "thumbnail") for p in ("p50_ms", "p95_ms", "p99_ms")
            ]
            results["latency"] = {"runs": runs, "median": _median_of(runs, keys)}
            print(f"[loadtest] latency, median of {len(runs)}: {json.dumps(results['latency']['median'])}", flush=True)
            if args.wrk:
                if shutil.which("wrk") is None:
                    print("[loadtest] wrk is not on PATH: skipping the wrk measurement", flush=True)
                else:
                    results["wrk"] = {}
                    for kind, path in (
                        ("demo", f"/api/v1/demos/{did}"),
                        ("thumbnail", f"/api/v1/demos/{did}/frames/{min(3, n - 1)}/thumbnail"),
                    ):
                        wruns = [
                            measure_wrk(
                                srv.base,
                                path,
                                clients=args.clients,
                                seconds=args.wrk_seconds,
                                work=work,
                                pid=srv.proc.pid,
                            )
                            for _ in range(max(1, args.repeats))
                        ]
                        wkeys = [
                            "p50_ms",
                            "p75_ms",
                            "p95_ms",
                            "p90_ms",
                            "p99_ms",
                            "throughput_rps",
                            "server_cpu_ms_per_request",
                            "loadavg_1min",
                            "errors",
                        ]
                        results["wrk"][kind] = {"runs": wruns, "median": _median_of(wruns, wkeys)}
                        print(
                            f"[loadtest] wrk {kind} ({wruns[0]['command']}), median of {len(wruns)}: "
                            f"{json.dumps(results['wrk'][kind]['median'])}",
                            flush=True,
                        )
        if not args.skip_extract:
            results["extraction"] = ex = measure_extraction(srv.base, work)
            print(f"[loadtest] extraction: {json.dumps(ex)}", flush=True)
    finally:
        srv.stop()
    results["machine"]["loadavg_end"] = os.getloadavg()
    print(f"[loadtest] load average (1, 5, 15 min): {results['machine']['loadavg_end']}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
