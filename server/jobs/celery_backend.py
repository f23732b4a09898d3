"""The distributed job backend: Celery with a Redis broker (``DITTO_JOB_BACKEND=celery``).

The broker only carries job ids; the job's state, progress and result live in the shared database
and blob store, exactly as with the embedded pool, so the API and every worker agree on one truth.
Tasks are acknowledged late and rejected when a worker is lost, so a job whose worker died is
redelivered to another worker (which may then re-claim the "running" job).
"""

from __future__ import annotations

import logging
import os
import socket
from typing import Any

from celery import Celery

from server.settings import Settings

__all__ = ["CeleryBackend", "make_celery", "TASK_NAME"]

log = logging.getLogger(__name__)
TASK_NAME = "ditto.run_job"


def make_celery(settings: Settings) -> Celery:
    app = Celery("ditto", broker=settings.celery_broker_url)
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_ignore_result=True,
        broker_connection_retry_on_startup=True,
        worker_hijack_root_logger=False,
        task_default_queue=settings.celery_queue,
    )

    @app.task(name=TASK_NAME, bind=True)  # type: ignore[untyped-decorator]
    def run_job_task(self: Any, job_id: int) -> str:
        from server.jobs.runner import run_job

        redelivered = bool((self.request.delivery_info or {}).get("redelivered"))
        worker = f"celery@{socket.gethostname()}:{os.getpid()}"
        return run_job(int(job_id), settings, worker=worker, allow_running=redelivered)

    return app


class CeleryBackend:
    name = "celery"

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.app = make_celery(settings)

    def start(self) -> None:
        pass

    def submit(self, job_id: int) -> None:
        self.app.send_task(TASK_NAME, args=[int(job_id)], queue=self.settings.celery_queue)

    def cancel(self, job_id: int) -> None:
        """Cooperative: the worker sees ``cancel_requested`` at its next progress report."""

    def shutdown(self) -> None:
        try:
            self.app.close()
        except Exception:
            log.debug("closing celery app failed", exc_info=True)
