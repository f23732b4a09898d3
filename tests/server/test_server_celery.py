"""The Celery backend against a real redis-server (``DITTO_TEST_REDIS_URL``, started by scripts/test.sh)
with two worker processes sharing the database and the blob store with the API."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_testlib import TERMINAL, submit, wait

from server.main import create_app
from server.settings import Settings

REDIS_URL = os.environ.get("DITTO_TEST_REDIS_URL")
pytestmark = [
    pytest.mark.redis,
    pytest.mark.slow,
    pytest.mark.skipif(not REDIS_URL, reason="DITTO_TEST_REDIS_URL is not set (scripts/test.sh starts a redis-server)"),
]
ROOT = Path(__file__).resolve().parents[2]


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
        ids = [submit(client, seconds=1.0) for _ in range(4)]
        done = [wait(client, i, TERMINAL, timeout=90.0) for i in ids]
        assert [j["status"] for j in done] == ["succeeded"] * 4, done
        pids = {int(j["worker"].rsplit(":", 1)[1]) for j in done}
        assert pids == {w.pid for w in workers}, "both worker processes must have taken jobs"
        assert all(j["worker"].startswith("celery@") for j in done)

        bad = submit(client, seconds=0.1, fail="celery failure propagates")
        job = wait(client, bad, {"failed", "succeeded"}, timeout=90.0)
        assert (job["status"], job["error"]) == ("failed", "celery failure propagates")

        long = submit(client, seconds=60)
        wait(client, long, {"running"}, timeout=90.0)
        assert client.post(f"/api/v1/jobs/{long}/cancel").status_code == 200
        assert wait(client, long, TERMINAL, timeout=20)["status"] == "cancelled"

        r = client.post(f"/api/v1/jobs/{bad}/retry")
        assert r.status_code == 202
        assert wait(client, bad, {"failed", "succeeded"}, timeout=90.0)["attempts"] == 2
