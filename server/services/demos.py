"""Demonstrations: importing a recording into the blob store + database, reading, editing, deleting."""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sqlalchemy import func, select, text
from sqlalchemy.orm import Session

from ditto_core.errors import DittoError, InvalidRecording
from ditto_core.recording import MaskKind, Recording
from server import schemas
from server.errors import Conflict, NotFound
from server.services import media
from server.services.cache import BodyCache, Cached, etag_of
from server.services.lookup import get_or_404
from server.services.uploads import (
    SavedUpload,
    check_zip,
    classify_upload,
    episode_root,
    make_workdir,
    remove_tree,
    safe_extract,
)
from server.settings import Settings
from storage.blobs import BlobNotFound, BlobStore
from storage.db import Database
from storage.gc import schedule_gc
from storage.models import Demo, Frame, LiveScene, LiveSource, Mask, MaskSource, utcnow

__all__ = [
    "EncodedRecording",
    "encode_recording",
    "load_upload",
    "import_recording",
    "import_upload",
    "get_demo",
    "list_demos",
    "demo_public",
    "demo_json",
    "frame_thumbnail",
    "update_demo",
    "delete_demo",
    "frames_public",
    "get_frame",
    "set_frame_bad",
    "get_mask",
    "put_mask",
    "delete_mask",
]

log = logging.getLogger(__name__)
API = "/api/v1"
Progress = Callable[[float, str], None]


@dataclass
class EncodedFrame:
    index: int
    rgb_sha: str
    depth_sha: str
    thumb_sha: str
    masks: dict[str, str] = field(default_factory=dict)  # kind -> sha


@dataclass
class EncodedRecording:
    """A recording written to the blob store, not yet in the database; ``created`` lists new blobs."""

    recording: Recording
    frames: list[EncodedFrame]
    created: list[str]

    def discard(self, blobs: BlobStore) -> None:
        for sha in self.created:
            blobs.delete(sha)


def encode_recording(
    rec: Recording,
    *,
    blobs: BlobStore,
    settings: Settings,
    max_frames: int | None = None,
    masks: bool = True,
    progress: Progress | None = None,
) -> EncodedRecording:
    """Read **every** frame (full validation) and store RGB, depth, thumbnail and masks as blobs.

    Any failure removes the blobs this call created and raises :class:`InvalidRecording`.
    """
    K = rec.intrinsics
    shape = (K.height, K.width)
    n = rec.num_frames if max_frames is None else min(rec.num_frames, max_frames)
    out = EncodedRecording(recording=rec, frames=[], created=[])

    def put(data: bytes) -> str:
        sha, created = blobs.put_bytes(data)
        if created:
            out.created.append(sha)
        return sha

    def encode_one(i: int) -> EncodedFrame:
        where = f"{rec.source}: frame {i}"
        try:
            rgb = np.asarray(rec.rgb(i))
            depth = np.asarray(rec.depth(i))
        except DittoError:
            raise
        except Exception as exc:  # a loader failing on damaged data is still the upload's fault
            raise InvalidRecording(f"{where}: unreadable ({type(exc).__name__}: {exc})") from None
        if rgb.shape != (*shape, 3) or rgb.dtype != np.uint8:
            raise InvalidRecording(
                f"{where}: rgb is {rgb.shape} {rgb.dtype}, expected ({shape[0]}, {shape[1]}, 3) uint8"
            )
        if depth.shape != shape:
            raise InvalidRecording(
                f"{where}: depth is {depth.shape[1] if depth.ndim > 1 else '?'}x{depth.shape[0]}, "
                f"rgb is {shape[1]}x{shape[0]}"
            )
        ef = EncodedFrame(
            index=i,
            rgb_sha=put(media.encode_rgb(rgb)),
            depth_sha=put(media.encode_depth(depth)),
            thumb_sha=put(media.encode_thumbnail(rgb, settings.thumbnail_width)),
        )
        if masks:
            for kind in MaskKind:
                try:
                    m = rec.mask(kind, i)
                except DittoError:
                    raise
                except Exception as exc:
                    raise InvalidRecording(f"{where}: unreadable {kind.value} mask ({exc})") from None
                if m is None:
                    continue
                m = np.asarray(m, dtype=bool)
                if m.shape != shape:
                    raise InvalidRecording(f"{where}: {kind.value} mask is {m.shape}, expected {shape}")
                if m.any():
                    ef.masks[kind.value] = put(media.encode_mask(m))
        return ef

    # A few threads (OpenCV's PNG codec releases the GIL); only that many frames are in memory at once.
    try:
        with ThreadPoolExecutor(max_workers=max(1, settings.import_threads), thread_name_prefix="import") as ex:
            try:
                for ef in ex.map(encode_one, range(n)):
                    out.frames.append(ef)
                    i = ef.index
                    if progress is not None and (i % 10 == 0 or i == n - 1):
                        progress((i + 1) / n, f"stored frame {i + 1}/{n}")
            except BaseException:
                ex.shutdown(wait=True, cancel_futures=True)
                raise
    except BaseException:
        out.discard(blobs)
        raise
    return out


def load_upload(upload: SavedUpload, *, settings: Settings, workdir: Path) -> Recording:
    """Unpack (zip) or open (npz) a saved upload with :func:`ditto_core.io.load_recording`."""
    from ditto_core.io import load_recording

    kind = classify_upload(upload)
    label = upload.filename or "upload"
    if kind == "npz":
        check_zip(upload.path, settings=settings, label=label).close()  # npz is a zip: same bomb checks
        target = workdir / "recording.npz"
        upload.path.replace(target)
        try:
            return load_recording(target)
        except DittoError as exc:
            raise InvalidRecording(str(exc).replace(str(target), label)) from None
    extracted = workdir / "episode"
    extracted.mkdir()
    safe_extract(upload.path, extracted, settings=settings, label=label)
    upload.cleanup()
    root = episode_root(extracted)
    try:
        return load_recording(root)
    except DittoError as exc:
        raise InvalidRecording(_relabel(str(exc), root, label)) from None


def _relabel(msg: str, root: Path, label: str) -> str:
    """Replace private temp paths in a core message by the upload's name."""
    return msg.replace(str(root), label)


def _intr(obj: Demo | LiveScene, rec: Recording) -> None:
    K = rec.intrinsics
    obj.width, obj.height, obj.fx, obj.fy, obj.cx, obj.cy = K.width, K.height, K.fx, K.fy, K.cx, K.cy


def import_recording(
    rec: Recording,
    *,
    db: Database,
    blobs: BlobStore,
    settings: Settings,
    name: str,
    task: str | None = None,
    is_sample: bool = False,
    progress: Progress | None = None,
) -> int:
    """Validate and store every frame, then insert Demo + Frames + Masks in one short transaction."""
    enc = encode_recording(rec, blobs=blobs, settings=settings, progress=progress)
    try:
        with db.write() as s:
            ts = rec.time_steps
            demo = Demo(
                name=name[:200],
                task=task,
                layout=rec.layout,
                is_sample=is_sample,
                num_frames=len(enc.frames),
                t_start=ts.t_start,
                t_stop=ts.t_stop,
                redirect={str(k): int(v) for k, v in dict(ts.redirect).items()},
            )
            _intr(demo, rec)
            s.add(demo)
            s.flush()
            frames = [
                Frame(demo_id=demo.id, index=f.index, rgb_sha=f.rgb_sha, depth_sha=f.depth_sha, thumb_sha=f.thumb_sha)
                for f in enc.frames
            ]
            s.add_all(frames)
            s.flush()
            now = utcnow()
            s.add_all(
                Mask(frame_id=fr.id, kind=k, source=MaskSource.IMPORTED.value, sha=sha, updated_at=now)
                for fr, f in zip(frames, enc.frames, strict=True)
                for k, sha in f.masks.items()
            )
            demo_id = demo.id
    except BaseException:
        enc.discard(blobs)
        raise
    return demo_id


def import_upload(upload: SavedUpload, *, db: Database, blobs: BlobStore, settings: Settings) -> int:
    """An uploaded .zip/.npz -> a new demo id. Nothing is left behind when it fails."""
    workdir = make_workdir(settings)
    try:
        rec = load_upload(upload, settings=settings, workdir=workdir)
        name = Path(upload.filename or "demo").stem or "demo"
        return import_recording(rec, db=db, blobs=blobs, settings=settings, name=name)
    finally:
        upload.cleanup()
        remove_tree(workdir)


def import_live_upload(upload: SavedUpload, *, db: Database, blobs: BlobStore, settings: Settings) -> int:
    """An uploaded live observation -> a LiveScene id (its first frame is stored)."""
    workdir = make_workdir(settings)
    try:
        rec = load_upload(upload, settings=settings, workdir=workdir)
        return store_live(rec, db=db, blobs=blobs, settings=settings, name=Path(upload.filename or "live").stem)
    finally:
        upload.cleanup()
        remove_tree(workdir)


def store_live(
    rec: Recording,
    *,
    db: Database,
    blobs: BlobStore,
    settings: Settings,
    name: str,
    source: LiveSource = LiveSource.UPLOAD,
    task: str | None = None,
    seed: int | None = None,
    state: dict[str, object] | None = None,
) -> int:
    enc = encode_recording(rec, blobs=blobs, settings=settings, max_frames=1, masks=False)
    try:
        with db.write() as s:
            f = enc.frames[0]
            live = LiveScene(
                name=(name or "live")[:200],
                source=source.value,
                task=task,
                seed=seed,
                num_frames=1,
                rgb_sha=f.rgb_sha,
                depth_sha=f.depth_sha,
                thumb_sha=f.thumb_sha,
                state=dict(state or {}),
            )
            _intr(live, rec)
            s.add(live)
            s.flush()
            return live.id
    except BaseException:
        enc.discard(blobs)
        raise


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
        intrinsics=schemas.IntrinsicsPublic(
            fx=demo.fx, fy=demo.fy, cx=demo.cx, cy=demo.cy, width=demo.width, height=demo.height
        ),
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
    try:
        data = blobs.read(sha)
    except BlobNotFound:
        raise NotFound(f"blob {sha[:12]}… is missing from the blob store") from None
    item = Cached(body=data, etag=f'"{sha}"')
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
    session.delete(demo)
    session.flush()
    schedule_gc(session, shas)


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
    sha, created = blobs.put_bytes(media.encode_mask(arr))
    try:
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
    except BaseException:
        if created:
            blobs.delete(sha)
        raise
    return m


def delete_mask(session: Session, demo_id: int, index: int, kind: str) -> None:
    m = get_mask(session, demo_id, index, kind)
    sha = m.sha
    session.delete(m)
    session.flush()
    schedule_gc(session, [sha])
