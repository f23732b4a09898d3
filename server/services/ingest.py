"""Importing a recording into the blob store + database: a demonstration (every frame, its masks) or a live
view (its first frame). Every frame is read and validated before one short transaction inserts the rows; a
failure removes the blobs the import created, so nothing is half-written."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sqlalchemy.orm import Session

from ditto_core.errors import DittoError, InvalidRecording
from ditto_core.recording import MaskKind, Recording
from server.services import media
from server.services.recordings import set_row_intrinsics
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
from storage.blobs import BlobStore, NewBlobs
from storage.db import Database
from storage.models import Demo, Frame, LiveScene, LiveSource, Mask, MaskSource, utcnow

__all__ = [
    "EncodedRecording",
    "encode_recording",
    "opened_upload",
    "import_recording",
    "import_upload",
    "import_live_upload",
    "store_live",
]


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
    """A recording written to the blob store, not yet in the database; ``blobs`` knows which blobs are new."""

    recording: Recording
    frames: list[EncodedFrame]
    blobs: NewBlobs

    @contextmanager
    def inserting(self, db: Database) -> Iterator[Session]:
        """One write transaction for this recording's rows; if it fails, the blobs it created are removed (those
        no concurrent write reused); once it committed, the claims on the blobs are dropped."""
        with self.blobs.committing(), db.write() as s:
            yield s

    def add_rows(self, s: Session, demo_id: int) -> None:
        """Add the Frame rows of this recording to demo ``demo_id`` and their imported Mask rows (in ``s``)."""
        frames = [
            Frame(demo_id=demo_id, index=f.index, rgb_sha=f.rgb_sha, depth_sha=f.depth_sha, thumb_sha=f.thumb_sha)
            for f in self.frames
        ]
        s.add_all(frames)
        s.flush()
        now = utcnow()
        s.add_all(
            Mask(frame_id=fr.id, kind=k, source=MaskSource.IMPORTED.value, sha=sha, updated_at=now)
            for fr, f in zip(frames, self.frames, strict=True)
            for k, sha in f.masks.items()
        )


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
    out = EncodedRecording(recording=rec, frames=[], blobs=NewBlobs(blobs))
    put = out.blobs.put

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
    with (
        out.blobs.discarded_on_error(),
        ThreadPoolExecutor(max_workers=max(1, settings.import_threads), thread_name_prefix="import") as ex,
    ):
        try:
            for ef in ex.map(encode_one, range(n)):
                out.frames.append(ef)
                i = ef.index
                if progress is not None and (i % 10 == 0 or i == n - 1):
                    progress((i + 1) / n, f"stored frame {i + 1}/{n}")
        except BaseException:
            ex.shutdown(wait=True, cancel_futures=True)
            raise
    return out


@contextmanager
def opened_upload(upload: SavedUpload, *, settings: Settings) -> Iterator[Recording]:
    """Unpack (zip) or open (npz) a saved upload with :func:`ditto_core.io.load_recording`, for one ``with``.

    Every typed error raised inside the block -- the loader's, and those of frames read lazily while they
    are stored -- names the upload (``ep.zip/depth/00002.npy``) instead of the private temp path, keeping
    its type. The upload and the temp files are removed when the block ends, however it ends.
    """
    from ditto_core.io import load_recording

    label = upload.filename or "upload"
    workdir = make_workdir(settings)
    stand_in = workdir  # the temp path that stands for the upload in messages
    try:
        try:
            if classify_upload(upload) == "npz":
                check_zip(upload.path, settings=settings, label=label).close()  # npz is a zip: same bomb checks
                stand_in = workdir / "recording.npz"
                upload.path.replace(stand_in)
            else:
                extracted = workdir / "episode"
                extracted.mkdir()
                safe_extract(upload.path, extracted, settings=settings, label=label)
                upload.cleanup()
                stand_in = episode_root(extracted)
            yield load_recording(stand_in)
        except DittoError as exc:
            msg = str(exc)
            if str(workdir) not in msg:
                raise
            raise type(exc)(msg.replace(str(stand_in), label).replace(str(workdir), label)) from None
    finally:
        upload.cleanup()
        remove_tree(workdir)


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
    with enc.inserting(db) as s:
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
        set_row_intrinsics(demo, rec.intrinsics)
        s.add(demo)
        s.flush()
        enc.add_rows(s, demo.id)
        demo_id = demo.id
    return demo_id


def import_upload(upload: SavedUpload, *, db: Database, blobs: BlobStore, settings: Settings) -> int:
    """An uploaded .zip/.npz -> a new demo id. Nothing is left behind when it fails."""
    with opened_upload(upload, settings=settings) as rec:
        name = Path(upload.filename or "demo").stem or "demo"
        return import_recording(rec, db=db, blobs=blobs, settings=settings, name=name)


def import_live_upload(upload: SavedUpload, *, db: Database, blobs: BlobStore, settings: Settings) -> int:
    """An uploaded live observation -> a LiveScene id (its first frame is stored)."""
    with opened_upload(upload, settings=settings) as rec:
        return store_live(rec, db=db, blobs=blobs, settings=settings, name=Path(upload.filename or "live").stem)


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
    with enc.inserting(db) as s:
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
        set_row_intrinsics(live, rec.intrinsics)
        s.add(live)
        s.flush()
        return live.id
