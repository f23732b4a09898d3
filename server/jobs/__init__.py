"""Job backends: the embedded process pool (default) and Celery + Redis."""

from __future__ import annotations

from server.jobs.base import JobBackend
from server.settings import Settings

__all__ = ["JobBackend", "make_backend"]


def make_backend(settings: Settings) -> JobBackend:
    """The backend ``settings.job_backend`` names (``pool`` or ``celery``)."""
    if settings.job_backend == "celery":
        from server.jobs.celery_backend import CeleryBackend

        return CeleryBackend(settings)
    from server.jobs.pool import PoolBackend

    return PoolBackend(settings)
