"""``/trajectories``, ``/live``, ``/warps``, ``/runs``."""

from __future__ import annotations

import json

from fastapi import APIRouter, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from pydantic import ValidationError

from server import schemas
from server.api.deps import BackendDep, BlobsDep, Id, SessionDep, StateDep
from server.api.routes._blobs import IMAGE_RESPONSES, blob_response
from server.api.routes._uploads import UPLOAD_ERRORS, upload_body
from server.errors import NotFound, PayloadTooLarge, UnsupportedMediaType
from server.services import ingest
from server.services import jobs as jobs_svc
from server.services import results as svc
from server.services.media import DEPTH_SCALE_M
from server.services.uploads import receive_upload

router = APIRouter(tags=["results"])


@router.get("/trajectories/{traj_id}", response_model=schemas.TrajectoryPublic)
def get_trajectory(traj_id: Id, session: SessionDep) -> schemas.TrajectoryPublic:
    return svc.trajectory_public(svc.get_trajectory(session, traj_id))


@router.post("/trajectories/{traj_id}/warp", status_code=status.HTTP_202_ACCEPTED, response_model=schemas.JobPublic)
def warp(traj_id: Id, body: schemas.WarpRequest, session: SessionDep, backend: BackendDep) -> schemas.JobPublic:
    return jobs_svc.job_public(svc.start_warp(session, traj_id, body, backend=backend))


LIVE_BODY = upload_body(json_schema="LiveCreate")


@router.post(
    "/live",
    status_code=status.HTTP_201_CREATED,
    response_model=schemas.LivePublic,
    openapi_extra=LIVE_BODY,
    responses={  # type: ignore[dict-item]
        202: {"model": schemas.JobPublic, "description": "a simulated scene is being generated"},
        **UPLOAD_ERRORS,
    },
)
async def create_live(request: Request, state: StateDep) -> schemas.LivePublic | JSONResponse:
    """Upload a live observation (multipart ``file``: 201 with the scene) or generate a simulated one
    (JSON ``{"task", "seed"}``: 202 with the job)."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype == "application/json":
        body = b""
        async for chunk in request.stream():
            body += chunk
            if len(body) > 64 * 1024:
                raise PayloadTooLarge("JSON body exceeds 65536 bytes")
        try:
            spec = schemas.LiveCreate.model_validate_json(body or b"null")
        except ValidationError as exc:
            errors = json.loads(exc.json(include_url=False))  # as FastAPI reports a body it parsed itself
            raise RequestValidationError([{**e, "loc": ["body", *e["loc"]]} for e in errors]) from None

        def _start() -> schemas.JobPublic:
            with state.db.write() as s:
                return jobs_svc.job_public(svc.start_live_scene(s, spec, backend=state.backend))

        job = await run_in_threadpool(_start)
        return JSONResponse(job.model_dump(mode="json"), status_code=status.HTTP_202_ACCEPTED)
    if ctype != "multipart/form-data":
        raise UnsupportedMediaType(
            "expected multipart/form-data (an uploaded observation) or application/json (a simulated scene), "
            f"got {ctype or 'none'!r}"
        )
    upload = await receive_upload(dict(request.headers), request.stream(), settings=state.settings)
    live_id = await run_in_threadpool(
        ingest.import_live_upload, upload, db=state.db, blobs=state.blobs, settings=state.settings
    )

    def _read() -> schemas.LivePublic:
        with state.db.read() as s:
            return svc.live_public(svc.get_live(s, live_id))

    return await run_in_threadpool(_read)


@router.get("/tasks", response_model=list[schemas.TaskPublic])
def list_tasks() -> list[schemas.TaskPublic]:
    """The tasks ``POST /live`` can simulate, in the paper's order."""
    return svc.list_tasks()


@router.get("/live", response_model=list[schemas.LivePublic])
def list_live(session: SessionDep) -> list[schemas.LivePublic]:
    return svc.list_live(session)


@router.get("/live/{live_id}", response_model=schemas.LivePublic)
def get_live(live_id: Id, session: SessionDep) -> schemas.LivePublic:
    return svc.live_public(svc.get_live(session, live_id))


@router.get("/live/{live_id}/{what}", response_class=Response, responses=IMAGE_RESPONSES)  # type: ignore[arg-type]
def live_image(live_id: Id, what: str, request: Request, session: SessionDep, blobs: BlobsDep) -> Response:
    """``rgb`` (PNG), ``depth`` (16-bit PNG, mm) or ``thumbnail`` (JPEG) of the live observation."""
    live = svc.get_live(session, live_id)
    if what == "rgb":
        return blob_response(request, blobs, live.rgb_sha, "image/png")
    if what == "depth":
        return blob_response(request, blobs, live.depth_sha, "image/png", headers={"X-Depth-Scale": str(DEPTH_SCALE_M)})
    if what == "thumbnail":
        return blob_response(request, blobs, live.thumb_sha, "image/jpeg")
    raise NotFound(f"unknown image {what!r}: valid are rgb, depth, thumbnail")


@router.delete("/live/{live_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_live(live_id: Id, session: SessionDep) -> Response:
    svc.delete_live(session, live_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/warps/{warp_id}", response_model=schemas.WarpPublic)
def get_warp(warp_id: Id, session: SessionDep) -> schemas.WarpPublic:
    return svc.warp_public(svc.get_warp(session, warp_id))


@router.post("/runs", status_code=status.HTTP_202_ACCEPTED, response_model=schemas.JobPublic)
def create_run(body: schemas.RunCreate, session: SessionDep, backend: BackendDep) -> schemas.JobPublic:
    return jobs_svc.job_public(svc.start_run(session, body, backend=backend))


@router.get("/runs", response_model=list[schemas.RunPublic])
def list_runs(session: SessionDep) -> list[schemas.RunPublic]:
    return svc.list_runs(session)


@router.get("/runs/{run_id}", response_model=schemas.RunPublic)
def get_run(run_id: Id, session: SessionDep) -> schemas.RunPublic:
    return svc.run_public(svc.get_run(session, run_id))


@router.get("/runs/{run_id}/video", response_class=Response, responses={200: {"content": {"video/mp4": {}}}, 404: {}})
def run_video(run_id: Id, request: Request, session: SessionDep, blobs: BlobsDep) -> Response:
    run = svc.get_run(session, run_id)
    if not run.video_sha or not blobs.exists(run.video_sha):
        raise NotFound(f"run {run_id} has no video")
    # FileResponse answers Range requests, which <video> uses to seek.
    return FileResponse(blobs.path(run.video_sha), media_type="video/mp4", headers={"ETag": f'"{run.video_sha}"'})
