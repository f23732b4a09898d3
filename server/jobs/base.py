"""The job-backend interface. A job is a row in the ``jobs`` table; a backend only decides *where*
:func:`server.jobs.runner.run_job` runs for a job id (an embedded process pool or Celery workers)."""

from __future__ import annotations

from typing import Protocol

__all__ = ["JobBackend"]


class JobBackend(Protocol):
    name: str

    def start(self) -> None:
        """Start workers (may be lazy); called at app start-up."""

    def submit(self, job_id: int) -> None:
        """Hand a committed, queued job to the workers."""

    def cancel(self, job_id: int) -> None:
        """Called after ``cancel_requested`` was committed for a running job."""

    def shutdown(self) -> None:
        """Stop workers; jobs they were running are put back in the queue."""
