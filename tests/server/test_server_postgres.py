"""The same models, migration, routes and jobs on PostgreSQL (``DITTO_TEST_POSTGRES_URL``, e.g.
``postgresql+psycopg://ditto@127.0.0.1:5439/postgres``; skipped when unset or psycopg is missing)."""

from __future__ import annotations

import os
import time
import uuid
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_testlib import Episodes, upload

from server.main import create_app
from server.services.jobs import create_job
from server.settings import Settings
from storage.models import JobKind

URL = os.environ.get("DITTO_TEST_POSTGRES_URL")
pytestmark = pytest.mark.skipif(not URL, reason="DITTO_TEST_POSTGRES_URL is not set (needs a PostgreSQL server)")


@pytest.fixture
def pg_url() -> str:
    """A fresh database per test on the given server."""
    pytest.importorskip("psycopg")
    from sqlalchemy import create_engine, text

    assert URL
    name = f"ditto_test_{uuid.uuid4().hex[:10]}"
    admin = create_engine(URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    yield URL.rsplit("/", 1)[0] + "/" + name
    with admin.connect() as c:
        c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


def test_postgres_upload_routes_and_jobs(tmp_path: Path, episodes: Episodes, pg_url: str) -> None:
    settings = Settings(data_dir=tmp_path / "d", database_url=pg_url, sample_demo=False, viewer=False, workers=1)
    with TestClient(create_app(settings)) as client:
        demo = upload(client, "ours.zip", episodes.zip(episodes.ours())).json()
        assert demo["mask_counts"]["object"] == 4
        did = demo["id"]
        assert client.patch(f"/api/v1/demos/{did}/frames/1", json={"bad": True}).json()["bad"] is True
        assert client.get(f"/api/v1/demos/{did}").json()["bad_frames"] == [1]
        r = client.get("/api/v1/demos/424242")
        assert (r.status_code, r.json()["detail"]) == (404, "demo 424242 not found")
        state = client.app.state.ditto  # type: ignore[attr-defined]
        with state.db.write() as s:
            job_id = create_job(s, backend=state.backend, kind=JobKind.SLEEP, params={"seconds": 0.2}).id
        t0 = time.monotonic()
        while (job := client.get(f"/api/v1/jobs/{job_id}").json())["status"] not in ("succeeded", "failed"):
            assert time.monotonic() - t0 < 60
            time.sleep(0.1)
        assert job["status"] == "succeeded" and job["created_at"].endswith("Z")
        assert client.delete(f"/api/v1/demos/{did}").status_code == 204
        assert client.get("/api/v1/demos").json() == []
    with TestClient(create_app(settings)) as client:  # migrations are idempotent at the next start
        assert client.get("/healthz").json()["database"] is True
