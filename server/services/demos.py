"""Demonstrations: reading, editing, deleting (importing one is :mod:`server.services.ingest`)."""

from __future__ import annotations

import logging

from sqlalchemy import func, select, text
from sqlalchemy.orm import Session

from ditto_core.recording import MaskKind
from server import schemas
from server.errors import Conflict, NotFound, RequestInvalid
from server.services import media
from server.services.cache import BodyCache, Cached, etag_of
from server.services.lookup import get_or_404, read_blob_or_404
from server.services.results import run_videos
from storage.blobs import BlobStore, NewBlobs
from storage.db import Database
from storage.gc import schedule_gc
from storage.models import Demo, Frame, Mask, MaskSource, Trajectory, WarpResult, utcnow

__all__ = [
    "get_demo",
    "list_demos",
    "demo_public",
    "demo_json",
    "frame_thumbnail",
    "update_demo",
    "delete_demo",
    "check_segment_request",
    "frames_public",
    "get_frame",
    "set_frame_bad",
    "get_mask",
    "put_mask",
    "delete_mask",
]

log = logging.getLogger(__name__)
API = "/api/v1"


# -- reading -----------------------------------------------------------------------------------
def get_demo(session: Session, demo_id: int) -> Demo:
    return get_or_404(session, Demo, demo_id, "demo")


def demo_public(session: Session, demo: Demo) -> schemas.DemoPublic:
    bad = list(session.scalars(select(Frame.index).where(Frame.demo_id == demo.id, Frame.bad).order_by(Frame.index)))
    counts = dict(
        session.execute(
            select(Mask.kind, func.count())
            .join(Frame, Mask.frame_id == Frame.id)
            .where(Frame.demo_id == demo.id)
            .group_by(Mask.kind)
        ).all()
    )
    return schemas.DemoPublic(
        id=demo.id,
        name=demo.name,
        task=demo.task,
        layout=demo.layout,
        is_sample=demo.is_sample,
        num_frames=demo.num_frames,
        t_start=demo.t_start,
        t_stop=demo.t_stop,
        intrinsics=schemas.IntrinsicsPublic.model_validate(demo),
        bad_frames=bad,
        mask_counts={k.value: int(counts.get(k.value, 0)) for k in MaskKind},
        created_at=demo.created_at,
    )


_DEMO_KEY_SQL = "SELECT created_at, version FROM demos WHERE id = :id"
_THUMB_SQL = 'SELECT thumb_sha FROM frames WHERE demo_id = :demo_id AND "index" = :index'


def demo_json(db: Database, cache: BodyCache, demo_id: int) -> Cached:
    """``GET /demos/{id}``'s JSON body and ETag; one single-row query when the body is cached.

    The cache key ``(id, created_at, version)`` is read fresh on every call, so a change committed by
    any process is served immediately (``Demo.version`` is bumped with it). On a miss the key is read
    before the body, in the same transaction: a cached body is never older than its key.
    """
    key_row = db.fetch_one(_DEMO_KEY_SQL, {"id": demo_id})
    if key_row is None:
        raise NotFound(f"demo {demo_id} not found")
    hit = cache.get(("demo", demo_id, *key_row))
    if hit is not None:
        return hit
    with db.read() as s:
        # the key as the fast path sees it (raw column values), then the body, in one transaction
        now = s.execute(text(_DEMO_KEY_SQL), {"id": demo_id}).first()
        if now is None:
            raise NotFound(f"demo {demo_id} not found")
        body = demo_public(s, get_demo(s, demo_id)).model_dump_json().encode()
    item = Cached(body=body, etag=etag_of(body))
    cache.put(("demo", demo_id, *tuple(now)), item)
    return item


def frame_thumbnail(db: Database, blobs: BlobStore, cache: BodyCache, demo_id: int, index: int) -> Cached:
    """A frame's JPEG thumbnail; cached by its content digest (immutable), looked up fresh each time."""
    row = db.fetch_one(_THUMB_SQL, {"demo_id": demo_id, "index": index})
    if row is None:
        with db.read() as s:
            get_frame(s, demo_id, index)  # raises the 404 that says what is missing
        raise NotFound(f"frame {index} of demo {demo_id} not found")  # deleted in between
    sha = str(row[0])
    hit = cache.get(("blob", sha))
    if hit is not None:
        return hit
    item = Cached(body=read_blob_or_404(blobs, sha), etag=f'"{sha}"')
    cache.put(("blob", sha), item)
    return item


def list_demos(session: Session, *, offset: int = 0, limit: int = 100) -> list[schemas.DemoPublic]:
    demos = session.scalars(select(Demo).order_by(Demo.id).offset(offset).limit(limit))
    return [demo_public(session, d) for d in demos]


def update_demo(session: Session, demo_id: int, update: schemas.DemoUpdate) -> Demo:
    demo = get_demo(session, demo_id)
    data = update.model_dump(exclude_unset=True)
    for key in ("t_start", "t_stop"):
        v = data.get(key)
        if v is not None and v >= demo.num_frames:
            raise Conflict(f"{key} must be a frame index in 0..{demo.num_frames - 1}, got {v}")
    t0 = data.get("t_start", demo.t_start)
    t1 = data.get("t_stop", demo.t_stop)
    if t0 is not None and t1 is not None and t0 > t1:
        raise Conflict(f"t_start ({t0}) must not be after t_stop ({t1})")
    for key, v in data.items():
        if key == "name" and v is None:
            continue
        setattr(demo, key, v)
    session.flush()
    return demo


def delete_demo(session: Session, demo_id: int) -> None:
    demo = get_demo(session, demo_id)
    shas: set[str] = set()
    for fr in session.scalars(select(Frame).where(Frame.demo_id == demo_id)):
        shas.update((fr.rgb_sha, fr.depth_sha, fr.thumb_sha))
    shas.update(
        session.scalars(select(Mask.sha).join(Frame, Mask.frame_id == Frame.id).where(Frame.demo_id == demo_id))
    )
    # the runs of its trajectories' warps go by the database's cascade: their videos with them
    its_trajectories = select(Trajectory.id).where(Trajectory.demo_id == demo_id)
    shas.update(run_videos(session, WarpResult.trajectory_id.in_(its_trajectories)))
    session.delete(demo)
    session.flush()
    schedule_gc(session, shas)


def check_segment_request(demo: Demo, body: schemas.SegmentRequest) -> None:
    """Refuse (422) what the core would refuse (:func:`ditto_core.segment.prompts.check_prompts`: prompts on
    frames the demo lacks or off its image) and ``frames`` past its end, before any job exists."""
    from ditto_core.segment.prompts import Prompt, check_prompts

    n = demo.num_frames
    prompts = [Prompt(MaskKind(p.kind), point=(p.x, p.y), positive=p.positive, frame=p.frame) for p in body.points]
    prompts += [Prompt(MaskKind(b.kind), box=tuple(b.box), frame=b.frame) for b in body.boxes]  # type: ignore[arg-type]
    check_prompts(prompts, num_frames=n, width=demo.width, height=demo.height, label=f"demo {demo.id}")
    missing = sorted({i for i in body.frames or [] if i >= n})
    if missing:
        raise RequestInvalid(f"frames {missing} requested, but demo {demo.id} has frames 0..{n - 1}")


def frame_url(demo_id: int, index: int, what: str) -> str:
    return f"{API}/demos/{demo_id}/frames/{index}/{what}"


def _frame_public(demo_id: int, fr: Frame, masks: list[Mask]) -> schemas.FramePublic:
    return schemas.FramePublic(
        index=fr.index,
        bad=fr.bad,
        rgb_url=frame_url(demo_id, fr.index, "rgb"),
        depth_url=frame_url(demo_id, fr.index, "depth"),
        thumbnail_url=frame_url(demo_id, fr.index, "thumbnail"),
        masks=[
            schemas.MaskInfo(kind=m.kind, source=m.source, url=frame_url(demo_id, fr.index, f"masks/{m.kind}"))  # type: ignore[arg-type]
            for m in sorted(masks, key=lambda m: m.kind)
        ],
    )


def frames_public(session: Session, demo_id: int) -> list[schemas.FramePublic]:
    get_demo(session, demo_id)
    frames = list(session.scalars(select(Frame).where(Frame.demo_id == demo_id).order_by(Frame.index)))
    by_frame: dict[int, list[Mask]] = {}
    for m in session.scalars(select(Mask).join(Frame, Mask.frame_id == Frame.id).where(Frame.demo_id == demo_id)):
        by_frame.setdefault(m.frame_id, []).append(m)
    return [_frame_public(demo_id, fr, by_frame.get(fr.id, [])) for fr in frames]


def get_frame(session: Session, demo_id: int, index: int) -> Frame:
    fr = session.scalar(select(Frame).where(Frame.demo_id == demo_id, Frame.index == index))
    if fr is None:
        demo = get_demo(session, demo_id)
        raise NotFound(f"frame {index} not found: demo {demo_id} has frames 0..{demo.num_frames - 1}")
    return fr


def frame_public(session: Session, demo_id: int, fr: Frame) -> schemas.FramePublic:
    masks = list(session.scalars(select(Mask).where(Mask.frame_id == fr.id)))
    return _frame_public(demo_id, fr, masks)


def set_frame_bad(session: Session, demo_id: int, index: int, *, bad: bool) -> schemas.FramePublic:
    fr = get_frame(session, demo_id, index)
    fr.bad = bad
    session.flush()
    return frame_public(session, demo_id, fr)


def _kind(kind: str) -> MaskKind:
    try:
        return MaskKind(kind)
    except ValueError:
        raise NotFound(f"unknown mask kind {kind!r}: valid kinds are object, secondary, hand") from None


def get_mask(session: Session, demo_id: int, index: int, kind: str) -> Mask:
    k = _kind(kind)
    fr = get_frame(session, demo_id, index)
    m = session.scalar(select(Mask).where(Mask.frame_id == fr.id, Mask.kind == k.value))
    if m is None:
        raise NotFound(f"frame {index} of demo {demo_id} has no {k.value} mask")
    return m


def put_mask(
    session: Session,
    demo_id: int,
    index: int,
    kind: str,
    data: bytes,
    *,
    blobs: BlobStore,
    source: MaskSource = MaskSource.EDITED,
) -> Mask:
    """Store a PNG mask for one frame (replacing any previous one)."""
    k = _kind(kind)
    fr = get_frame(session, demo_id, index)
    demo = fr.demo
    arr = media.decode_mask(data, (demo.height, demo.width))
    new = NewBlobs(blobs)
    sha = new.put(media.encode_mask(arr))
    Database.on_commit(session, new.release)  # the claim holds until the request's transaction commits
    with new.discarded_on_error():
        m = session.scalar(select(Mask).where(Mask.frame_id == fr.id, Mask.kind == k.value))
        old = None
        if m is None:
            m = Mask(frame_id=fr.id, kind=k.value, source=source.value, sha=sha)
            session.add(m)
        else:
            old, m.sha, m.source, m.updated_at = m.sha, sha, source.value, utcnow()
        session.flush()
        if old and old != sha:
            schedule_gc(session, [old])
    return m


def delete_mask(session: Session, demo_id: int, index: int, kind: str) -> None:
    m = get_mask(session, demo_id, index, kind)
    sha = m.sha
    session.delete(m)
    session.flush()
    schedule_gc(session, [sha])
