"""Jobs as the API sees them: create (and hand to the backend after commit), read, cancel, retry,
and start-up recovery of jobs a previous server process left running."""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from server import schemas
from server.errors import Conflict
from server.jobs.base import JobBackend
from server.services.lookup import get_or_404
from storage.db import Database
from storage.models import Job, JobKind, JobStatus, utcnow

__all__ = [
    "create_job",
    "get_job",
    "job_public",
    "list_jobs",
    "cancel_job",
    "retry_job",
    "recover_jobs",
    "RESULT_URLS",
]

log = logging.getLogger(__name__)
API = "/api/v1"
RESULT_URLS = {
    "demo": f"{API}/demos/{{id}}",
    "trajectory": f"{API}/trajectories/{{id}}",
    "live": f"{API}/live/{{id}}",
    "warp": f"{API}/warps/{{id}}",
    "run": f"{API}/runs/{{id}}",
    "masks": f"{API}/demos/{{id}}/frames",
}


def create_job(session: Session, *, backend: JobBackend, kind: JobKind, params: dict[str, Any]) -> Job:
    """Insert a queued job; it is submitted to ``backend`` once the session commits."""
    job = Job(kind=kind.value, params=params, status=JobStatus.QUEUED.value, stage="queued", backend=backend.name)
    session.add(job)
    session.flush()
    job_id = job.id
    Database.on_commit(session, lambda: backend.submit(job_id))
    return job


def get_job(session: Session, job_id: int) -> Job:
    return get_or_404(session, Job, job_id, "job")


def job_public(job: Job) -> schemas.JobPublic:
    url = None
    if job.result_type and job.result_id is not None and job.result_type in RESULT_URLS:
        url = RESULT_URLS[job.result_type].format(id=job.result_id)
    return schemas.JobPublic(
        id=job.id,
        kind=JobKind(job.kind),
        status=JobStatus(job.status),
        progress=job.progress,
        stage=job.stage,
        error=job.error,
        result_url=url,
        params=dict(job.params or {}),
        attempts=job.attempts,
        worker=job.worker,
        created_at=job.created_at,
        started_at=job.started_at,
        finished_at=job.finished_at,
    )


def list_jobs(
    session: Session, *, status: JobStatus | None = None, kind: JobKind | None = None, limit: int = 100
) -> list[Job]:
    q = select(Job).order_by(Job.id.desc()).limit(limit)
    if status is not None:
        q = q.where(Job.status == status.value)
    if kind is not None:
        q = q.where(Job.kind == kind.value)
    return list(session.scalars(q))


def cancel_job(session: Session, job_id: int, *, backend: JobBackend) -> Job:
    """Queued: cancelled at once. Running: flagged; the worker stops at its next progress report."""
    job = get_job(session, job_id)
    status = JobStatus(job.status)
    if status.terminal:
        raise Conflict(f"job {job_id} has already finished with status {status.value}; it cannot be cancelled")
    job.cancel_requested = True
    if status is JobStatus.QUEUED:
        job.status, job.stage, job.finished_at = JobStatus.CANCELLED.value, "cancelled", utcnow()
    else:
        job.stage = "cancelling"
        Database.on_commit(session, lambda: backend.cancel(job_id))
    session.flush()
    return job


def retry_job(session: Session, job_id: int, *, backend: JobBackend) -> Job:
    """Put a failed or cancelled job back in the queue (same id, same parameters)."""
    job = get_job(session, job_id)
    status = JobStatus(job.status)
    if status not in (JobStatus.FAILED, JobStatus.CANCELLED):
        raise Conflict(f"job {job_id} has status {status.value}; only failed or cancelled jobs can be retried")
    job.status, job.stage, job.progress = JobStatus.QUEUED.value, "queued (retry)", 0.0
    job.error, job.cancel_requested, job.finished_at, job.started_at, job.worker = None, False, None, None, None
    job.result_type, job.result_id = None, None
    job.backend = backend.name
    session.flush()
    Database.on_commit(session, lambda: backend.submit(job_id))
    return job


def recover_jobs(db: Database, *, backend: JobBackend, requeue: bool) -> tuple[int, int]:
    """At start-up: jobs left "running" by a previous process of this backend are re-queued (once) or
    failed with a reason; every queued job is handed to the backend. Returns (requeued, failed).

    Only the embedded pool is recovered here: Celery workers outlive API restarts and redeliver their own
    unacknowledged tasks.
    """
    requeued = failed = 0
    if backend.name != "pool":
        return 0, 0
    with db.write() as s:
        for job in s.scalars(select(Job).where(Job.status == JobStatus.RUNNING.value, Job.backend == "pool")):
            if job.cancel_requested:
                job.status, job.stage, job.finished_at = JobStatus.CANCELLED.value, "cancelled", utcnow()
            elif requeue and job.attempts < 2:
                job.status, job.stage, job.progress = JobStatus.QUEUED.value, "re-queued after a server restart", 0.0
                requeued += 1
            else:
                job.status, job.stage, job.finished_at = JobStatus.FAILED.value, "failed", utcnow()
                job.error = (
                    f"the server stopped while this job was running (attempt {job.attempts}); "
                    "it was not restarted automatically -- retry it"
                )
                failed += 1
        queued = list(s.scalars(select(Job.id).where(Job.status == JobStatus.QUEUED.value, Job.backend == "pool")))
    for job_id in queued:
        backend.submit(job_id)
    if requeued or failed:
        log.warning("job recovery: %d re-queued, %d failed", requeued, failed)
    return requeued, failed
