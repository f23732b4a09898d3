"""Running one job, in whichever process a backend chose: claim it, call its task, record the outcome.

Progress goes to the database (throttled), so any API process can report it; cancellation is a flag
in the database that the progress callback checks (cooperative), backed by the pool killing a job
that ignores it for ``cancel_grace_s``.
"""

from __future__ import annotations

import logging
import os
import socket
import time
import traceback
from dataclasses import dataclass
from functools import lru_cache

from sqlalchemy import update

from ditto_core.errors import DittoError
from server.errors import JobCancelled
from server.settings import Settings
from storage.blobs import BlobStore
from storage.db import Database
from storage.models import Job, JobStatus, utcnow

__all__ = ["WorkerContext", "context_for", "run_job", "worker_name", "Progress"]

log = logging.getLogger(__name__)


def worker_name(prefix: str = "pool") -> str:
    return f"{prefix}@{socket.gethostname()}:{os.getpid()}"


@dataclass
class WorkerContext:
    settings: Settings
    db: Database
    blobs: BlobStore


@lru_cache(maxsize=4)
def _context(settings_json: str) -> WorkerContext:
    settings = Settings.model_validate_json(settings_json)
    blobs = BlobStore(settings.blob_dir, fsync=settings.blob_fsync)
    return WorkerContext(settings=settings, db=Database(settings.resolved_database_url, blobs=blobs), blobs=blobs)


def context_for(settings: Settings) -> WorkerContext:
    """One database engine and blob store per process and settings."""
    return _context(settings.model_dump_json())


class Progress:
    """The ``progress(fraction, stage)`` callback handed to core functions."""

    def __init__(self, ctx: WorkerContext, job_id: int, *, min_interval_s: float = 0.25) -> None:
        self.ctx, self.job_id, self.min_interval_s = ctx, job_id, min_interval_s
        self._last = 0.0
        self._stage = ""
        self.lo, self.hi = 0.0, 1.0  # sub-range for nested stages
        self.write_s = 0.0  # time spent recording progress (bookkeeping overhead of the job)
        self.writes = 0

    def sub(self, lo: float, hi: float) -> Progress:
        p = Progress(self.ctx, self.job_id, min_interval_s=self.min_interval_s)
        p.lo, p.hi = self.lo + (self.hi - self.lo) * lo, self.lo + (self.hi - self.lo) * hi
        return p

    def __call__(self, fraction: float, stage: str) -> None:
        now = time.monotonic()
        if stage == self._stage and now - self._last < self.min_interval_s and fraction < 1.0:
            return
        self._last, self._stage = now, stage
        f = self.lo + (self.hi - self.lo) * min(max(float(fraction), 0.0), 1.0)
        self.writes += 1
        t0 = time.perf_counter()
        try:
            self._write(f, stage)
        finally:
            self.write_s += time.perf_counter() - t0

    def _write(self, f: float, stage: str) -> None:
        with self.ctx.db.write() as s:
            job = s.get(Job, self.job_id)
            if job is None:
                raise JobCancelled(f"job {self.job_id} was deleted")
            if job.cancel_requested:
                raise JobCancelled(f"job {self.job_id} was cancelled")
            job.progress = round(f, 4)
            job.stage = str(stage)[:200]

    def check(self) -> None:
        """Raise :class:`JobCancelled` when cancellation was requested (without writing progress)."""
        with self.ctx.db.read() as s:
            job = s.get(Job, self.job_id)
            if job is None or job.cancel_requested:
                raise JobCancelled(f"job {self.job_id} was cancelled")


def claim(ctx: WorkerContext, job_id: int, *, worker: str, allow_running: bool = False) -> bool:
    """Atomically move a queued job to running; False when someone else has it or it was cancelled."""
    allowed = [JobStatus.QUEUED.value] + ([JobStatus.RUNNING.value] if allow_running else [])
    with ctx.db.write() as s:
        res = s.execute(
            update(Job)
            .where(Job.id == job_id, Job.status.in_(allowed), Job.cancel_requested.is_(False))
            .values(
                status=JobStatus.RUNNING.value,
                worker=worker,
                started_at=utcnow(),
                attempts=Job.attempts + 1,
                stage="starting",
                progress=0.0,
                error=None,
            )
        )
        return bool(res.rowcount)  # type: ignore[attr-defined]


def finish(
    ctx: WorkerContext,
    job_id: int,
    status: JobStatus,
    *,
    error: str | None = None,
    result: tuple[str, int] | None = None,
    worker: str | None = None,
) -> None:
    """Record the outcome, unless the job is no longer this worker's (e.g. failed by the supervisor)."""
    values: dict[str, object] = {"status": status.value, "finished_at": utcnow(), "error": error}
    if status is JobStatus.SUCCEEDED:
        values.update(progress=1.0, stage="done")
    elif status is JobStatus.CANCELLED:
        values.update(stage="cancelled")
    else:
        values.update(stage="failed")
    if result is not None:
        values.update(result_type=result[0], result_id=result[1])
    cond = [Job.id == job_id, Job.status == JobStatus.RUNNING.value]
    if worker is not None:
        cond.append(Job.worker == worker)
    with ctx.db.write() as s:
        s.execute(update(Job).where(*cond).values(**values))


def run_job(job_id: int, settings: Settings, *, worker: str | None = None, allow_running: bool = False) -> str:
    """Claim and run job ``job_id``; returns the final status value (or ``"skipped"``)."""
    from server.services.tasks import TASKS

    ctx = context_for(settings)
    worker = worker or worker_name()
    if not claim(ctx, job_id, worker=worker, allow_running=allow_running):
        return "skipped"
    with ctx.db.read() as s:
        job = s.get(Job, job_id)
        assert job is not None
        kind, params = job.kind, dict(job.params or {})
    progress = Progress(ctx, job_id)
    t0 = time.perf_counter()
    try:
        task = TASKS.get(kind)
        if task is None:
            raise DittoError(f"unknown job kind {kind!r}: valid kinds are {', '.join(sorted(TASKS))}")
        result = task(ctx=ctx, job_id=job_id, params=params, progress=progress)
    except JobCancelled:
        finish(ctx, job_id, JobStatus.CANCELLED, worker=worker)
        return JobStatus.CANCELLED.value
    except DittoError as exc:
        log.info("job %s (%s) failed: %s", job_id, kind, exc)
        finish(ctx, job_id, JobStatus.FAILED, error=str(exc) or type(exc).__name__, worker=worker)
        return JobStatus.FAILED.value
    except Exception as exc:
        log.error("job %s (%s) crashed:\n%s", job_id, kind, traceback.format_exc())
        finish(ctx, job_id, JobStatus.FAILED, error=f"internal error: {type(exc).__name__}: {exc}", worker=worker)
        return JobStatus.FAILED.value
    log.info("job %s (%s) succeeded in %.2f s", job_id, kind, time.perf_counter() - t0)
    finish(ctx, job_id, JobStatus.SUCCEEDED, result=result, worker=worker)
    return JobStatus.SUCCEEDED.value
