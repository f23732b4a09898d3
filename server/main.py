"""The FastAPI application factory: ``create_app(settings)``.

Routes live under ``/api/v1`` (plus ``/healthz``); the static web UI from ``webui/`` is mounted at
``/`` after them. Typed ``DittoError``s become 4xx answers whose ``detail`` is the error message.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import APIRouter, Depends, FastAPI, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy import select

from ditto_core.errors import DittoError
from server import __version__
from server.api.deps import AppState, require_token
from server.api.hotpath import HotPathMiddleware
from server.api.routes import demos, health, jobs, results
from server.errors import Unauthorized, status_for
from server.jobs import make_backend
from server.services.cache import BodyCache
from server.services.jobs import create_job, recover_jobs
from server.settings import Settings
from storage.blobs import BlobStore
from storage.db import Database
from storage.models import Demo, Job, JobKind, JobStatus

__all__ = ["create_app", "WEBUI_DIR", "API_PREFIX"]

log = logging.getLogger(__name__)
API_PREFIX = "/api/v1"
WEBUI_DIR = Path(__file__).resolve().parents[1] / "webui"


def _sweep_tmp(settings: Settings, older_than_s: float = 3600.0) -> None:
    """Remove leftovers of imports interrupted by a crash (only old ones: workers may share the dir)."""
    tmp = settings.tmp_dir
    if not tmp.is_dir():
        return
    now = time.time()
    for p in tmp.iterdir():
        try:
            if now - p.stat().st_mtime > older_than_s:
                shutil.rmtree(p) if p.is_dir() else p.unlink()
        except OSError:
            continue


def schedule_sample_demo(state: AppState) -> int | None:
    """Queue the sample-demo job unless a sample exists or was already made (or is being made)."""
    with state.db.write() as s:
        if s.scalar(select(Demo.id).where(Demo.is_sample).limit(1)) is not None:
            return None
        done = s.scalar(
            select(Job.id)
            .where(
                Job.kind == JobKind.SAMPLE_DEMO.value,
                Job.status.in_([JobStatus.QUEUED.value, JobStatus.RUNNING.value, JobStatus.SUCCEEDED.value]),
            )
            .limit(1)
        )
        if done is not None:
            return None
        job = create_job(
            s,
            backend=state.backend,
            kind=JobKind.SAMPLE_DEMO,
            params={"task": "coke_tray", "seed": 0, "resolution": [int(v) for v in state.settings.sample_resolution]},
        )
        return job.id


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app: database (migrated to head), blob store, job backend, routes, web UI."""
    settings = settings or Settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    blobs = BlobStore(settings.blob_dir, fsync=settings.blob_fsync)
    db = Database(settings.resolved_database_url, blobs=blobs)
    db.migrate()
    state = AppState(
        settings=settings,
        db=db,
        blobs=blobs,
        backend=make_backend(settings),
        cache=BodyCache(settings.response_cache_bytes),
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        _sweep_tmp(settings)
        blobs.sweep_tmp()
        state.backend.start()
        try:
            recover_jobs(db, backend=state.backend, requeue=settings.requeue_on_restart)
        except Exception:
            log.exception("job recovery failed")
        if settings.sample_demo:
            try:
                job_id = schedule_sample_demo(state)
                if job_id is not None:
                    log.info("rendering the sample demonstration in the background (job %s)", job_id)
            except Exception:
                log.exception("could not schedule the sample demonstration")
        yield
        state.backend.shutdown()
        db.dispose()

    app = FastAPI(
        title="DITTO Studio",
        version=__version__,
        description="One-shot imitation from a single RGB-D demonstration: demos, masks, trajectories, warps, runs.",
        lifespan=lifespan,
    )
    app.state.ditto = state

    @app.exception_handler(DittoError)
    async def _ditto_error(request: Request, exc: DittoError) -> JSONResponse:
        code = status_for(exc)
        headers = {"WWW-Authenticate": "Bearer"} if isinstance(exc, Unauthorized) else None
        return JSONResponse({"detail": str(exc)}, status_code=code, headers=headers)

    if settings.hot_path:  # added first: CORS (below) wraps it
        app.add_middleware(HotPathMiddleware)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"], allow_headers=["*"]
        )

    api = APIRouter(prefix=API_PREFIX, dependencies=[Depends(require_token)])
    api.include_router(demos.router)
    api.include_router(results.router)
    api.include_router(jobs.router)
    api.include_router(health.router)
    app.include_router(health.health_router)
    app.include_router(health.health_router, prefix=API_PREFIX)
    app.include_router(api)
    webui = settings.webui_dir or WEBUI_DIR
    if webui.is_dir():
        app.mount("/", StaticFiles(directory=webui, html=True), name="webui")
    else:
        log.warning("no web UI at %s (set DITTO_WEBUI_DIR); serving the API only", webui)
    return app
