"""The Celery backend against a real redis-server (``DITTO_TEST_REDIS_URL``, started by scripts/test.sh)
with two worker processes sharing the database and the blob store with the API."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.main import create_app
from server.services.jobs import create_job
from server.settings import Settings
from storage.models import JobKind

REDIS_URL = os.environ.get("DITTO_TEST_REDIS_URL")
pytestmark = [
    pytest.mark.redis,
    pytest.mark.slow,
    pytest.mark.skipif(not REDIS_URL, reason="DITTO_TEST_REDIS_URL is not set (scripts/test.sh starts a redis-server)"),
]
ROOT = Path(__file__).resolve().parents[2]


def _submit(client: TestClient, **params: object) -> int:
    state = client.app.state.ditto  # type: ignore[attr-defined]
    with state.db.write() as s:
        return create_job(s, backend=state.backend, kind=JobKind.SLEEP, params=dict(params)).id


def _wait(client: TestClient, job_id: int, until: set[str], timeout: float = 90.0) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] in until:
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not reach {until}: {job}")


@pytest.fixture
def celery_env(tmp_path: Path):
    assert REDIS_URL
    queue = f"ditto-test-{uuid.uuid4().hex[:8]}"
    env = {
        **os.environ,
        "DITTO_JOB_BACKEND": "celery",
        "DITTO_CELERY_BROKER_URL": REDIS_URL,
        "DITTO_CELERY_QUEUE": queue,
        "DITTO_DATA_DIR": str(tmp_path / "data"),
        "DITTO_BLOB_FSYNC": "false",
        "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
    }
    settings = Settings(
        data_dir=tmp_path / "data",
        job_backend="celery",
        celery_broker_url=REDIS_URL,
        celery_queue=queue,
        sample_demo=False,
        viewer=False,
        blob_fsync=False,
    )
    app = create_app(settings)  # migrates the shared database before the workers start
    logs = [open(tmp_path / f"worker{i}.log", "wb") for i in range(2)]  # noqa: SIM115 (closed in finally)
    workers = [
        subprocess.Popen(
            [sys.executable, "-m", "ditto_core.cli", "worker", "--name", f"w{i}-{queue}@%h", "--loglevel", "WARNING"],
            env=env,
            cwd=ROOT,
            stdout=logs[i],
            stderr=subprocess.STDOUT,
        )
        for i in range(2)
    ]
    try:
        yield app, workers
    finally:
        for w in workers:
            w.send_signal(signal.SIGTERM)
        for w in workers:
            try:
                w.wait(timeout=15)
            except subprocess.TimeoutExpired:
                w.kill()
                w.wait()
        for f in logs:
            f.close()


def test_two_celery_workers_share_the_jobs(celery_env) -> None:
    app, workers = celery_env
    with TestClient(app) as client:
        assert client.get("/healthz").json()["job_backend"] == "celery"
        ids = [_submit(client, seconds=1.0) for _ in range(4)]
        done = [_wait(client, i, {"succeeded", "failed", "cancelled"}) for i in ids]
        assert [j["status"] for j in done] == ["succeeded"] * 4, done
        pids = {int(j["worker"].rsplit(":", 1)[1]) for j in done}
        assert pids == {w.pid for w in workers}, "both worker processes must have taken jobs"
        assert all(j["worker"].startswith("celery@") for j in done)

        bad = _submit(client, seconds=0.1, fail="celery failure propagates")
        job = _wait(client, bad, {"failed", "succeeded"})
        assert (job["status"], job["error"]) == ("failed", "celery failure propagates")

        long = _submit(client, seconds=60)
        _wait(client, long, {"running"})
        assert client.post(f"/api/v1/jobs/{long}/cancel").status_code == 200
        assert _wait(client, long, {"cancelled", "failed", "succeeded"}, timeout=20)["status"] == "cancelled"

        r = client.post(f"/api/v1/jobs/{bad}/retry")
        assert r.status_code == 202
        assert _wait(client, bad, {"failed", "succeeded"})["attempts"] == 2
