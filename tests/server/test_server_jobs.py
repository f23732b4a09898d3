"""Jobs on the embedded process pool: success, failure, cancel, retry, events, restart recovery,
and a worker that dies -- a job never stays "running"."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_testlib import submit, wait

from ditto_core.errors import DittoError
from server.main import create_app
from server.services.tasks import require
from server.settings import Settings
from storage.models import Job, JobStatus


def test_success_failure_and_retry(client: TestClient) -> None:
    ok = submit(client, seconds=0.3)
    bad = submit(client, seconds=0.1, fail="the probe failed on purpose")
    job = wait(client, ok)
    assert (job["status"], job["progress"], job["stage"], job["error"], job["attempts"]) == (
        "succeeded",
        1.0,
        "done",
        None,
        1,
    )
    assert job["worker"].startswith("pool@") and job["started_at"] and job["finished_at"]
    job = wait(client, bad)
    assert (job["status"], job["error"], job["stage"]) == ("failed", "the probe failed on purpose", "failed")

    r = client.post(f"/api/v1/jobs/{ok}/retry")
    assert (r.status_code, r.json()["detail"]) == (
        409,
        f"job {ok} has status succeeded; only failed or cancelled jobs can be retried",
    )
    r = client.post(f"/api/v1/jobs/{ok}/cancel")
    assert (r.status_code, r.json()["detail"]) == (
        409,
        f"job {ok} has already finished with status succeeded; it cannot be cancelled",
    )
    r = client.post(f"/api/v1/jobs/{bad}/retry")
    assert r.status_code == 202 and r.json()["status"] == "queued" and r.json()["error"] is None
    # a queued job names no worker and no start: the last attempt's are gone with its outcome
    assert (r.json()["worker"], r.json()["started_at"], r.json()["finished_at"]) == (None, None, None)
    job = wait(client, bad)
    assert (job["status"], job["attempts"]) == ("failed", 2)


def test_cancel_running_and_queued_then_retry(client: TestClient) -> None:
    long = submit(client, seconds=30)
    queued = submit(client, seconds=30)  # one worker: this one waits behind `long`
    wait(client, long, {"running"})
    r = client.post(f"/api/v1/jobs/{queued}/cancel")
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    r = client.post(f"/api/v1/jobs/{long}/cancel")
    assert r.status_code == 200 and r.json()["stage"] == "cancelling"
    t0 = time.monotonic()
    job = wait(client, long, timeout=10)
    assert job["status"] == "cancelled" and time.monotonic() - t0 < 5
    # a cancelled job can be retried; give it a short duration through the same parameters
    state = client.app.state.ditto  # type: ignore[attr-defined]
    with state.db.write() as s:
        s.get(Job, long).params = {"seconds": 0.2}
    assert client.post(f"/api/v1/jobs/{long}/retry").status_code == 202
    assert wait(client, long)["status"] == "succeeded"
    assert client.get(f"/api/v1/jobs/{queued}").json()["status"] == "cancelled"  # never ran


def test_job_ignoring_cancel_is_killed_and_worker_replaced(client: TestClient) -> None:
    stubborn = submit(client, seconds=60, ignore_cancel=True)
    wait(client, stubborn, {"running"})
    client.post(f"/api/v1/jobs/{stubborn}/cancel")
    job = wait(client, stubborn, timeout=20)
    assert job["status"] == "cancelled"
    after = submit(client, seconds=0.1)
    assert wait(client, after, timeout=60)["status"] == "succeeded"


def test_worker_crash_fails_the_job_with_a_reason(client: TestClient) -> None:
    victim = submit(client, seconds=60)
    job = wait(client, victim, {"running"})
    pid = int(job["worker"].rsplit(":", 1)[1])
    os.kill(pid, signal.SIGKILL)
    job = wait(client, victim, timeout=20)
    assert job["status"] == "failed"
    assert job["error"] == "the worker process died (exit code -9) while running this job"
    assert wait(client, submit(client, seconds=0.1))["status"] == "succeeded"


def test_events_stream_until_the_end(client: TestClient) -> None:
    job_id = submit(client, seconds=1.0)
    events: list[tuple[str, dict]] = []
    with client.stream("GET", f"/api/v1/jobs/{job_id}/events") as r:
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/event-stream")
        event = None
        for line in r.iter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("data: ") and event:
                events.append((event, json.loads(line[6:])))
                if event == "end":
                    break
    assert events[-1][0] == "end" and events[-1][1]["status"] == "succeeded"
    progress = [e[1]["progress"] for e in events]
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert {e[1]["status"] for e in events} >= {"succeeded"}


def test_restart_recovery(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "d", sample_demo=False, viewer=False, workers=1)
    app = create_app(settings)
    state = app.state.ditto
    with state.db.write() as s:  # what a crashed server leaves behind
        once = Job(
            kind="sleep", params={"seconds": 0.1}, status="running", backend="pool", attempts=1, worker="pool@x:1"
        )
        twice = Job(
            kind="sleep", params={"seconds": 0.1}, status="running", backend="pool", attempts=2, worker="pool@x:2"
        )
        asked = Job(kind="sleep", params={}, status="running", backend="pool", attempts=1, cancel_requested=True)
        waiting = Job(kind="sleep", params={"seconds": 0.1}, status="queued", backend="pool")
        s.add_all([once, twice, asked, waiting])
        s.flush()
        ids = once.id, twice.id, asked.id, waiting.id
    state.backend.shutdown()
    with TestClient(create_app(settings)) as client:
        a, b, c, d = (client.get(f"/api/v1/jobs/{i}").json() for i in ids)
        assert b["status"] == "failed"
        assert b["error"] == (
            "the server stopped while this job was running (attempt 2); it was not restarted automatically -- retry it"
        )
        assert c["status"] == "cancelled"
        assert wait(client, ids[0])["status"] == "succeeded"
        assert wait(client, ids[3])["status"] == "succeeded"
        # stopping the server with a job running puts it back in the queue ...
        long = submit(client, seconds=3)
        wait(client, long, {"running"})
    with TestClient(create_app(settings)) as client:
        # ... and the next start runs it to the end
        job = wait(client, long)
        assert job["status"] == "succeeded"
        assert all(j["status"] != "running" for j in client.get("/api/v1/jobs").json())


def test_missing_core_function_fails_with_a_clear_reason() -> None:
    with pytest.raises(DittoError) as exc:
        require("ditto_core.not_written_yet", "run_on_robot", job="run")
    assert str(exc.value) == (
        "ditto_core.not_written_yet.run_on_robot is not available (No module named 'ditto_core.not_written_yet'); "
        "run jobs cannot run in this installation"
    )
    with pytest.raises(DittoError, match="ditto_core.errors.nope is not available; x jobs cannot run"):
        require("ditto_core.errors", "nope", job="x")


def test_job_status_enum_is_closed() -> None:
    assert {s.value for s in JobStatus} == {"queued", "running", "succeeded", "failed", "cancelled"}


def test_process_alive_tells_running_from_gone_zombie_and_reused() -> None:

    from server.jobs.pool import process_alive, process_identity

    me = process_identity(os.getpid())
    assert process_alive(me)
    pid = os.fork()
    if pid == 0:  # the child exits at once and stays a zombie until reaped
        os._exit(0)
    child = process_identity(pid)
    deadline = time.monotonic() + 10
    while process_alive(child) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not process_alive(child), "a zombie is not alive"
    os.waitpid(pid, 0)
    assert not process_alive(child)
    if me[1] is not None:
        assert not process_alive((os.getpid(), "1"))  # same pid, another start time: a re-used pid


def test_a_worker_whose_api_process_is_gone_stops(settings: Settings) -> None:
    """Killed with -9, the API cannot stop its workers; they must not live on (and take the next server's jobs)."""
    import multiprocessing as mp

    from server.jobs.pool import _worker_main, process_identity

    pid = os.fork()
    if pid == 0:
        os._exit(0)
    gone = process_identity(pid)
    os.waitpid(pid, 0)
    ctx = mp.get_context("fork")
    worker = ctx.Process(target=_worker_main, args=(settings.model_dump_json(), ctx.Queue(), "w", gone))
    worker.start()
    worker.join(timeout=20)
    if worker.is_alive():
        worker.kill()
        pytest.fail("the worker kept running without its API process")
    assert worker.exitcode == 0
