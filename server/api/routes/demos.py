"""``/demos``: upload, list, read, edit, delete; frames, masks, bad flags; segment and extract jobs."""

from __future__ import annotations

from fastapi import APIRouter, Request, Response, status
from fastapi.concurrency import run_in_threadpool

from server import schemas
from server.api.deps import BackendDep, BlobsDep, Id, Index, Limit, Offset, ReadSessionDep, SessionDep, StateDep
from server.api.routes._blobs import IMAGE_RESPONSES, IMMUTABLE, REVALIDATE, blob_response, cached_response
from server.api.routes._uploads import UPLOAD_ERRORS, upload_body
from server.errors import PayloadTooLarge, RequestInvalid, UnsupportedMediaType
from server.services import demos as svc
from server.services import ingest
from server.services import jobs as jobs_svc
from server.services.media import DEPTH_SCALE_M
from server.services.uploads import receive_upload
from storage.models import JobKind, MaskSource

router = APIRouter(prefix="/demos", tags=["demos"])

UPLOAD_BODY = upload_body("a .zip of an episode (DITTO, masks/ or generic layout) or an .npz")


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=schemas.DemoPublic,
    openapi_extra=UPLOAD_BODY,
    responses=UPLOAD_ERRORS,
)  # type: ignore[arg-type]
async def upload_demo(request: Request, state: StateDep) -> schemas.DemoPublic:
    """Upload a demonstration; it is validated completely before anything is stored."""
    upload = await receive_upload(dict(request.headers), request.stream(), settings=state.settings)
    demo_id = await run_in_threadpool(
        ingest.import_upload, upload, db=state.db, blobs=state.blobs, settings=state.settings
    )

    def _read() -> schemas.DemoPublic:
        with state.db.read() as s:
            return svc.demo_public(s, svc.get_demo(s, demo_id))

    return await run_in_threadpool(_read)


@router.get("", response_model=list[schemas.DemoPublic])
def list_demos(session: SessionDep, offset: Offset = 0, limit: Limit = 100) -> list[schemas.DemoPublic]:
    return svc.list_demos(session, offset=max(offset, 0), limit=min(max(limit, 1), 1000))


@router.get("/{demo_id}", response_model=schemas.DemoPublic, responses={304: {"description": "not modified (ETag)"}})
async def get_demo(demo_id: Id, request: Request, state: StateDep) -> Response:
    """The demo; pre-serialised and cached until it (or a frame or mask of it) changes; ``ETag``, 304."""
    return cached_response(request, svc.demo_json(state.db, state.cache, demo_id), "application/json", REVALIDATE)


@router.patch("/{demo_id}", response_model=schemas.DemoPublic)
def update_demo(demo_id: Id, update: schemas.DemoUpdate, session: SessionDep) -> schemas.DemoPublic:
    return svc.demo_public(session, svc.update_demo(session, demo_id, update))


@router.delete("/{demo_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_demo(demo_id: Id, session: SessionDep) -> Response:
    svc.delete_demo(session, demo_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{demo_id}/frames", response_model=list[schemas.FramePublic])
def list_frames(demo_id: Id, session: SessionDep) -> list[schemas.FramePublic]:
    return svc.frames_public(session, demo_id)


@router.get("/{demo_id}/frames/{index}/rgb", response_class=Response, responses=IMAGE_RESPONSES)  # type: ignore[arg-type]
async def frame_rgb(demo_id: Id, index: Index, request: Request, session: ReadSessionDep, blobs: BlobsDep) -> Response:
    return blob_response(request, blobs, svc.get_frame(session, demo_id, index).rgb_sha, "image/png")


@router.get("/{demo_id}/frames/{index}/depth", response_class=Response, responses=IMAGE_RESPONSES)  # type: ignore[arg-type]
async def frame_depth(
    demo_id: Id, index: Index, request: Request, session: ReadSessionDep, blobs: BlobsDep
) -> Response:
    """16-bit PNG, millimetres (``X-Depth-Scale`` metres per unit), 0 = invalid."""
    sha = svc.get_frame(session, demo_id, index).depth_sha
    return blob_response(request, blobs, sha, "image/png", headers={"X-Depth-Scale": str(DEPTH_SCALE_M)})


@router.get("/{demo_id}/frames/{index}/thumbnail", response_class=Response, responses=IMAGE_RESPONSES)  # type: ignore[arg-type]
async def frame_thumbnail(demo_id: Id, index: Index, request: Request, state: StateDep) -> Response:
    item = svc.frame_thumbnail(state.db, state.blobs, state.cache, demo_id, index)
    return cached_response(request, item, "image/jpeg", IMMUTABLE)


@router.patch("/{demo_id}/frames/{index}", response_model=schemas.FramePublic)
def update_frame(demo_id: Id, index: Index, update: schemas.FrameUpdate, session: SessionDep) -> schemas.FramePublic:
    return svc.set_frame_bad(session, demo_id, index, bad=update.bad)


@router.get("/{demo_id}/frames/{index}/masks/{kind}", response_class=Response, responses=IMAGE_RESPONSES)  # type: ignore[arg-type]
async def get_mask(
    demo_id: Id, index: Index, kind: str, request: Request, session: ReadSessionDep, blobs: BlobsDep
) -> Response:
    """8-bit PNG, 255 inside; header ``X-Mask-Source``: auto|prompt|imported|edited."""
    m = svc.get_mask(session, demo_id, index, kind)
    return blob_response(request, blobs, m.sha, "image/png", immutable=False, headers={"X-Mask-Source": m.source})


MASK_BODY = {
    "requestBody": {"required": True, "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}}
}


@router.put("/{demo_id}/frames/{index}/masks/{kind}", response_model=schemas.FramePublic, openapi_extra=MASK_BODY)
async def put_mask(demo_id: Id, index: Index, kind: str, request: Request, state: StateDep) -> schemas.FramePublic:
    """Replace a mask with an edited one: body is a PNG (non-zero = inside) of the frame's size."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype != "image/png":
        raise UnsupportedMediaType(f"expected an image/png body, got content type {ctype or 'none'!r}")
    limit = state.settings.max_mask_bytes
    chunks: list[bytes] = []
    size = 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise PayloadTooLarge(f"mask exceeds the limit of {limit} bytes")
        chunks.append(chunk)
    data = b"".join(chunks)
    if not data:
        raise RequestInvalid("empty body: expected a PNG mask")

    def _put() -> schemas.FramePublic:
        with state.db.write() as s:
            svc.put_mask(s, demo_id, index, kind, data, blobs=state.blobs, source=MaskSource.EDITED)
            return svc.frame_public(s, demo_id, svc.get_frame(s, demo_id, index))

    return await run_in_threadpool(_put)


@router.delete("/{demo_id}/frames/{index}/masks/{kind}", status_code=status.HTTP_204_NO_CONTENT)
def delete_mask(demo_id: Id, index: Index, kind: str, session: SessionDep) -> Response:
    svc.delete_mask(session, demo_id, index, kind)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post("/{demo_id}/segment", status_code=status.HTTP_202_ACCEPTED, response_model=schemas.JobPublic)
def segment(demo_id: Id, body: schemas.SegmentRequest, session: SessionDep, backend: BackendDep) -> schemas.JobPublic:
    svc.check_segment_request(svc.get_demo(session, demo_id), body)
    params = {"demo_id": demo_id, **body.model_dump(mode="json")}
    return jobs_svc.job_public(jobs_svc.create_job(session, backend=backend, kind=JobKind.SEGMENT, params=params))


@router.post("/{demo_id}/extract", status_code=status.HTTP_202_ACCEPTED, response_model=schemas.JobPublic)
def extract(
    demo_id: Id, session: SessionDep, backend: BackendDep, body: schemas.ExtractRequest | None = None
) -> schemas.JobPublic:
    svc.get_demo(session, demo_id)
    body = body or schemas.ExtractRequest()
    params = {"demo_id": demo_id, **body.model_dump(mode="json")}
    return jobs_svc.job_public(jobs_svc.create_job(session, backend=backend, kind=JobKind.EXTRACT, params=params))


@router.get("/{demo_id}/trajectories", response_model=list[schemas.TrajectoryPublic])
def list_trajectories(demo_id: Id, session: SessionDep) -> list[schemas.TrajectoryPublic]:
    from server.services import results

    svc.get_demo(session, demo_id)
    return results.trajectories_of(session, demo_id)
