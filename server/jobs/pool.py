"""The embedded job backend: a few worker processes on this machine, fed from the ``jobs`` table.

Workers are started lazily (first submitted job) with the ``forkserver`` method: the API process has
threads, so forking it is unsafe, but a single-threaded fork server that has imported the job code once
starts each worker in milliseconds instead of re-importing everything (``spawn``, the fallback).
Each worker takes job ids from a queue and, when idle, also scans
the table for queued jobs, so nothing depends on the queue surviving. A supervisor thread in the
API process respawns dead workers, fails (or cancels) the job a dead worker was running -- a job is
never left "running" -- and kills a worker whose job ignores cancellation for ``cancel_grace_s``.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import queue
import signal
import socket
import threading
import time
from datetime import timedelta
from multiprocessing.process import BaseProcess
from typing import Any

from sqlalchemy import select, update

from server.jobs.runner import context_for, run_job
from server.settings import Settings
from storage.models import Job, JobStatus, utcnow

__all__ = ["PoolBackend"]

log = logging.getLogger(__name__)


def process_identity(pid: int) -> tuple[int, str | None]:
    """``(pid, start time)`` of a running process (the start time from ``/proc``, None where there is none):
    what :func:`process_alive` recognises it by, so a re-used pid is not taken for it."""
    return pid, _proc_stat(pid)[1]


def _proc_stat(pid: int) -> tuple[str | None, str | None]:
    """(state, start time) of ``pid`` from ``/proc/<pid>/stat``; (None, None) when it cannot be read."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()  # after "pid (comm)": state is field 3, starttime 22
    except (OSError, IndexError):
        return None, None
    return fields[0], fields[19]


def process_alive(identity: tuple[int, str | None]) -> bool:
    """Whether the process :func:`process_identity` described still runs (a zombie does not)."""
    pid, start = identity
    if start is None:  # no /proc: only whether the pid exists
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    state, now = _proc_stat(pid)
    return state is not None and state not in ("Z", "X") and now == start


def _worker_main(settings_json: str, q: Any, name: str, api: tuple[int, str | None] | None = None) -> None:
    """Entry point of a pool worker process. ``api``: the API process (:func:`process_identity`); when it is
    gone (killed without stopping its workers) the worker stops too instead of taking the next server's jobs."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {name} %(levelname)s %(name)s: %(message)s")
    settings = Settings.model_validate_json(settings_json)
    ctx = context_for(settings)
    worker = f"pool@{socket.gethostname()}:{os.getpid()}"
    while True:
        try:
            job_id = q.get(timeout=2.0)
        except queue.Empty:
            if api is not None and not process_alive(api):
                log.warning("the API process %s is gone: this worker stops", api[0])
                return
            job_id = _next_queued(ctx)
            if job_id is None:
                continue
        except (EOFError, OSError):
            return
        if job_id is None:  # sentinel: shut down
            return
        try:
            run_job(int(job_id), settings, worker=worker)
        except Exception:
            log.exception("job %s: runner error", job_id)


def _next_queued(ctx: Any) -> int | None:
    with ctx.db.read() as s:
        return s.scalar(
            select(Job.id)
            .where(Job.status == JobStatus.QUEUED.value, Job.backend == "pool", Job.cancel_requested.is_(False))
            .order_by(Job.id)
            .limit(1)
        )


class PoolBackend:
    """``DITTO_JOB_BACKEND=pool`` (default): ``settings.workers`` processes on this machine."""

    name = "pool"

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._mp: Any
        if "forkserver" in mp.get_all_start_methods():
            self._mp = mp.get_context("forkserver")
            self._mp.set_forkserver_preload(["server.services.tasks"])
        else:  # pragma: no cover - platforms without fork
            self._mp = mp.get_context("spawn")
        self._queue: Any = None
        self._procs: list[BaseProcess] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._supervisor: threading.Thread | None = None
        self._started = False
        self._host = socket.gethostname()

    # -- lifecycle ----------------------------------------------------------------------------------
    def start(self) -> None:
        """Nothing to do until the first job arrives (keeps start-up fast)."""

    def _ensure_started(self) -> None:
        with self._lock:
            if self._started or self._stop.is_set():
                return
            self._queue = self._mp.Queue()
            for i in range(self.settings.workers):
                self._procs.append(self._spawn(i))
            self._supervisor = threading.Thread(target=self._supervise, name="ditto-pool-supervisor", daemon=True)
            self._supervisor.start()
            self._started = True

    def _spawn(self, i: int) -> BaseProcess:
        p = self._mp.Process(
            target=_worker_main,
            args=(self.settings.model_dump_json(), self._queue, f"worker-{i}", process_identity(os.getpid())),
            name=f"ditto-worker-{i}",
            daemon=True,
        )
        p.start()
        log.info("started job worker %s (pid %s)", p.name, p.pid)
        return p

    def submit(self, job_id: int) -> None:
        self._ensure_started()
        self._queue.put(int(job_id))

    def cancel(self, job_id: int) -> None:
        """Cooperative first (the job's progress callback sees the flag); the supervisor kills it after the grace."""

    def worker_ids(self) -> set[str]:
        return {f"pool@{self._host}:{p.pid}" for p in self._procs}

    def shutdown(self) -> None:
        self._stop.set()
        with self._lock:
            procs, self._procs = self._procs, []
            if not self._started:
                return
            for _ in procs:
                try:
                    self._queue.put(None)
                except Exception:
                    break
        deadline = time.monotonic() + 2.0
        for p in procs:
            p.join(timeout=max(0.0, deadline - time.monotonic()))
        for p in procs:
            if p.is_alive():
                p.terminate()
                p.join(timeout=2.0)
            if p.is_alive():
                p.kill()
                p.join(timeout=1.0)
        names = [f"pool@{self._host}:{p.pid}" for p in procs]
        self._requeue_or_fail(names, reason="the server stopped while this job was running")
        if self._supervisor is not None:
            self._supervisor.join(timeout=2.0)
        if self._queue is not None:
            self._queue.close()
            self._queue.join_thread()

    # -- supervision --------------------------------------------------------------------------------
    def _supervise(self) -> None:
        while not self._stop.wait(0.5):
            try:
                self._check_workers()
                self._enforce_cancel()
            except Exception:
                log.exception("pool supervisor error")

    def _check_workers(self) -> None:
        with self._lock:
            if self._stop.is_set():
                return
            for i, p in enumerate(self._procs):
                if p.is_alive():
                    continue
                name = f"pool@{self._host}:{p.pid}"
                self._fail_jobs_of(name, f"the worker process died (exit code {p.exitcode}) while running this job")
                self._procs[i] = self._spawn(i)

    def _fail_jobs_of(self, worker: str, reason: str) -> None:
        ctx = context_for(self.settings)
        with ctx.db.write() as s:
            for job in s.scalars(select(Job).where(Job.worker == worker, Job.status == JobStatus.RUNNING.value)):
                job.finished_at = utcnow()
                if job.cancel_requested:
                    job.status, job.stage = JobStatus.CANCELLED.value, "cancelled"
                else:
                    job.status, job.stage, job.error = JobStatus.FAILED.value, "failed", reason

    def _requeue_or_fail(self, workers: list[str], *, reason: str) -> None:
        if not workers:
            return
        ctx = context_for(self.settings)
        with ctx.db.write() as s:
            s.execute(
                update(Job)
                .where(Job.worker.in_(workers), Job.status == JobStatus.RUNNING.value, Job.cancel_requested.is_(True))
                .values(status=JobStatus.CANCELLED.value, stage="cancelled", finished_at=utcnow())
            )
            s.execute(
                update(Job)
                .where(Job.worker.in_(workers), Job.status == JobStatus.RUNNING.value)
                .values(status=JobStatus.QUEUED.value, stage=f"re-queued: {reason}", progress=0.0)
            )

    def _enforce_cancel(self) -> None:
        ctx = context_for(self.settings)
        grace = timedelta(seconds=self.settings.cancel_grace_s)
        by_name = {f"pool@{self._host}:{p.pid}": p for p in self._procs}
        with ctx.db.read() as s:
            stuck = list(
                s.execute(
                    select(Job.id, Job.worker, Job.updated_at).where(
                        Job.status == JobStatus.RUNNING.value, Job.cancel_requested.is_(True)
                    )
                ).tuples()
            )
        now = utcnow()
        for job_id, worker, updated in stuck:
            p = by_name.get(worker or "")
            if p is None or updated is None:
                continue
            if updated.tzinfo is None:
                updated = updated.replace(tzinfo=now.tzinfo)
            if now - updated > grace and p.is_alive():
                log.warning("job %s ignores cancellation; killing worker pid %s", job_id, p.pid)
                p.kill()
