"""``/jobs``: status, server-sent events, cancel, retry."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator

from fastapi import APIRouter, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from server import schemas
from server.api.deps import BackendDep, Id, Limit, ReadSessionDep, SessionDep, StateDep
from server.services import jobs as svc
from storage.models import JobKind, JobStatus

router = APIRouter(prefix="/jobs", tags=["jobs"])


@router.get("", response_model=list[schemas.JobPublic])
def list_jobs(
    session: SessionDep, status: JobStatus | None = None, kind: JobKind | None = None, limit: Limit = 100
) -> list[schemas.JobPublic]:
    return [svc.job_public(j) for j in svc.list_jobs(session, status=status, kind=kind, limit=min(max(limit, 1), 1000))]


@router.get("/{job_id}", response_model=schemas.JobPublic)
async def get_job(job_id: Id, session: ReadSessionDep) -> schemas.JobPublic:
    return svc.job_public(svc.get_job(session, job_id))


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    responses={
        200: {"content": {"text/event-stream": {}}, "description": "`job` events until the job finishes, then `end`"}
    },
)
async def job_events(job_id: Id, request: Request, state: StateDep) -> StreamingResponse:
    """Server-sent events: ``event: job`` with the Job JSON on every change, ``event: end`` when finished."""

    def _read() -> schemas.JobPublic:
        with state.db.read() as s:
            return svc.job_public(svc.get_job(s, job_id))

    first = await run_in_threadpool(_read)  # 404 before the stream starts

    async def stream() -> AsyncIterator[str]:
        job, last, idle = first, "", 0.0
        yield "retry: 1000\n\n"
        while True:
            data = json.dumps(job.model_dump(mode="json"))
            if data != last:
                yield f"event: job\ndata: {data}\n\n"
                last, idle = data, 0.0
            if job.status.terminal:
                yield f"event: end\ndata: {data}\n\n"
                return
            await asyncio.sleep(0.25)
            idle += 0.25
            if idle >= 15.0:
                yield ": keep-alive\n\n"
                idle = 0.0
            if await request.is_disconnected():
                return
            job = await run_in_threadpool(_read)

    return StreamingResponse(
        stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    )


@router.post("/{job_id}/cancel", response_model=schemas.JobPublic)
def cancel_job(job_id: Id, session: SessionDep, backend: BackendDep) -> schemas.JobPublic:
    """Queued jobs are cancelled at once; running ones stop at their next progress report (status stays
    ``running`` with stage ``cancelling`` until then)."""
    return svc.job_public(svc.cancel_job(session, job_id, backend=backend))


@router.post("/{job_id}/retry", status_code=status.HTTP_202_ACCEPTED, response_model=schemas.JobPublic)
def retry_job(job_id: Id, session: SessionDep, backend: BackendDep) -> schemas.JobPublic:
    return svc.job_public(svc.retry_job(session, job_id, backend=backend))
