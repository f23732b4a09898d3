"""ORM models of DITTO Studio (SQLAlchemy 2, typed ``Mapped`` columns).

The database holds metadata and references; pixel data (RGB, depth, masks, thumbnails, videos)
lives in the content-addressed blob store (:mod:`storage.blobs`) and is referenced by its
sha256 hex digest. Documents produced by the core (TRAJ, WARPED, RUN) are stored unchanged as JSON.
Types are portable (SQLite and PostgreSQL).
"""

from __future__ import annotations

import enum
from datetime import datetime, timezone
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    event,
    select,
    update,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, UOWTransaction, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

__all__ = [
    "Base",
    "Demo",
    "Frame",
    "Mask",
    "MaskSource",
    "Trajectory",
    "LiveScene",
    "LiveSource",
    "WarpResult",
    "Run",
    "Job",
    "JobStatus",
    "JobKind",
    "BLOB_COLUMNS",
    "utcnow",
]

SHA = String(64)


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class UTCDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC datetimes on every backend (SQLite drops the offset; we put it back)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is not None and value.tzinfo is not None:
            value = value.astimezone(timezone.utc)
            if dialect.name == "sqlite":
                value = value.replace(tzinfo=None)
        return value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=timezone.utc)
        return value


class Base(DeclarativeBase):
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON}


class MaskSource(str, enum.Enum):
    """Where a mask came from."""

    AUTO = "auto"  # automatic segmentation
    PROMPT = "prompt"  # segmentation with user point/box prompts
    IMPORTED = "imported"  # part of the uploaded episode
    EDITED = "edited"  # uploaded by the user through PUT .../masks/{kind}


class LiveSource(str, enum.Enum):
    UPLOAD = "upload"
    SIMULATED = "simulated"


class JobStatus(str, enum.Enum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def terminal(self) -> bool:
        return self in (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)


class JobKind(str, enum.Enum):
    SEGMENT = "segment"
    EXTRACT = "extract"
    WARP = "warp"
    RUN = "run"
    LIVE_SCENE = "live_scene"  # generate a simulated live scene
    SAMPLE_DEMO = "sample_demo"  # render and import the bundled sample demonstration
    SLEEP = "sleep"  # internal: a cancellable no-op used by tests and health checks


class CameraColumns:
    """The pinhole intrinsics of a recording's camera, in pixels (``ditto_core.camera.Intrinsics``'s fields):
    image ``width`` x ``height``, focal lengths ``fx``, ``fy``, principal point ``cx``, ``cy``."""

    width: Mapped[int] = mapped_column(Integer)
    height: Mapped[int] = mapped_column(Integer)
    fx: Mapped[float] = mapped_column(Float)
    fy: Mapped[float] = mapped_column(Float)
    cx: Mapped[float] = mapped_column(Float)
    cy: Mapped[float] = mapped_column(Float)


class Demo(CameraColumns, Base):
    __tablename__ = "demos"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    task: Mapped[str | None] = mapped_column(String(100), default=None)
    layout: Mapped[str] = mapped_column(String(32))
    is_sample: Mapped[bool] = mapped_column(Boolean, default=False)
    num_frames: Mapped[int] = mapped_column(Integer)
    t_start: Mapped[int | None] = mapped_column(Integer, default=None)
    t_stop: Mapped[int | None] = mapped_column(Integer, default=None)
    redirect: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    # Incremented in the same transaction as every change of the demo, its frames or their masks (the
    # flush hook at the end of this module), so ``(id, created_at, version)`` identifies what
    # ``GET /demos/{id}`` shows: the API's response cache and ETag are keyed by it.
    version: Mapped[int] = mapped_column(Integer, default=1, server_default="1")

    frames: Mapped[list[Frame]] = relationship(
        back_populates="demo", cascade="all, delete-orphan", passive_deletes=True, order_by="Frame.index"
    )
    trajectories: Mapped[list[Trajectory]] = relationship(
        back_populates="demo", cascade="all, delete-orphan", passive_deletes=True
    )


class Frame(Base):
    __tablename__ = "frames"
    __table_args__ = (UniqueConstraint("demo_id", "index", name="uq_frames_demo_index"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    demo_id: Mapped[int] = mapped_column(ForeignKey("demos.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    rgb_sha: Mapped[str] = mapped_column(SHA)
    depth_sha: Mapped[str] = mapped_column(SHA)
    thumb_sha: Mapped[str] = mapped_column(SHA)
    bad: Mapped[bool] = mapped_column(Boolean, default=False)

    demo: Mapped[Demo] = relationship(back_populates="frames")
    masks: Mapped[list[Mask]] = relationship(back_populates="frame", cascade="all, delete-orphan", passive_deletes=True)


class Mask(Base):
    __tablename__ = "masks"
    __table_args__ = (UniqueConstraint("frame_id", "kind", name="uq_masks_frame_kind"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    frame_id: Mapped[int] = mapped_column(ForeignKey("frames.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(16))  # ditto_core.recording.MaskKind value
    source: Mapped[str] = mapped_column(String(16))  # MaskSource value
    sha: Mapped[str] = mapped_column(SHA)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, onupdate=utcnow)

    frame: Mapped[Frame] = relationship(back_populates="masks")


class Trajectory(Base):
    __tablename__ = "trajectories"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    demo_id: Mapped[int] = mapped_column(ForeignKey("demos.id", ondelete="CASCADE"), index=True)
    method: Mapped[str] = mapped_column(String(64))
    config: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    document: Mapped[dict[str, Any]] = mapped_column(JSON)  # ditto_core.documents.TrajDocument
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)

    demo: Mapped[Demo] = relationship(back_populates="trajectories")


class LiveScene(CameraColumns, Base):
    __tablename__ = "live_scenes"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    source: Mapped[str] = mapped_column(String(16))  # LiveSource value
    task: Mapped[str | None] = mapped_column(String(100), default=None)
    seed: Mapped[int | None] = mapped_column(Integer, default=None)
    num_frames: Mapped[int] = mapped_column(Integer)
    rgb_sha: Mapped[str] = mapped_column(SHA)  # frame 0 (the observation used for warping)
    depth_sha: Mapped[str] = mapped_column(SHA)
    thumb_sha: Mapped[str] = mapped_column(SHA)
    state: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)  # simulated scene description
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class WarpResult(Base):
    __tablename__ = "warp_results"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    trajectory_id: Mapped[int] = mapped_column(ForeignKey("trajectories.id", ondelete="CASCADE"), index=True)
    live_id: Mapped[int] = mapped_column(ForeignKey("live_scenes.id", ondelete="CASCADE"), index=True)
    method: Mapped[str] = mapped_column(String(64))
    config: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    document: Mapped[dict[str, Any]] = mapped_column(JSON)  # ditto_core.documents.WarpedDocument
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class Run(Base):
    __tablename__ = "runs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    warp_id: Mapped[int] = mapped_column(ForeignKey("warp_results.id", ondelete="CASCADE"), index=True)
    success: Mapped[bool] = mapped_column(Boolean)
    phases: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    document: Mapped[dict[str, Any]] = mapped_column(JSON)  # ditto_core.documents.RunDocument
    video_sha: Mapped[str | None] = mapped_column(SHA, default=None)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)


class Job(Base):
    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_status_backend", "status", "backend"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))  # JobKind value
    status: Mapped[str] = mapped_column(String(16), default=JobStatus.QUEUED.value)  # JobStatus value
    params: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    stage: Mapped[str] = mapped_column(String(200), default="queued")
    error: Mapped[str | None] = mapped_column(Text, default=None)
    result_type: Mapped[str | None] = mapped_column(String(32), default=None)
    result_id: Mapped[int | None] = mapped_column(Integer, default=None)
    backend: Mapped[str] = mapped_column(String(16), default="pool")
    worker: Mapped[str | None] = mapped_column(String(200), default=None)  # "host:pid" of the runner
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), default=None)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime(), default=None)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), default=utcnow, onupdate=utcnow)


# Every column that references a blob, for garbage collection of unreferenced blobs.
BLOB_COLUMNS = (
    Frame.rgb_sha,
    Frame.depth_sha,
    Frame.thumb_sha,
    Mask.sha,
    LiveScene.rgb_sha,
    LiveScene.depth_sha,
    LiveScene.thumb_sha,
    Run.video_sha,
)


# -- Demo.version: bumped on every change of a demo, its frames or their masks --------------------
# A hook on every ORM session (API, pool and Celery workers alike): before a flush it collects the demos
# whose row, frames or masks are new, changed or deleted; after it, one UPDATE increments their
# ``version`` in the same transaction. Writes must go through the ORM unit of work (``session.add``,
# attribute changes, ``session.delete``); a bulk ``update()``/``delete()`` of frames or masks must bump
# ``Demo.version`` itself. ``tests/server/test_server_cache.py`` checks every write path.
_BUMP_KEY = "ditto_bump_demos"


@event.listens_for(Session, "before_flush")
def _collect_changed_demos(session: Session, _flush: UOWTransaction, _instances: object) -> None:
    demo_ids: set[int] = session.info.setdefault(_BUMP_KEY, set())
    frame_ids: set[int] = set()
    for obj in (*session.new, *session.dirty, *session.deleted):
        if obj in session.dirty and not session.is_modified(obj, include_collections=False):
            continue
        if isinstance(obj, Frame):
            if obj.demo_id is not None:
                demo_ids.add(obj.demo_id)
        elif isinstance(obj, Mask):
            fid = obj.frame_id if obj.frame_id is not None else (obj.frame.id if obj.frame is not None else None)
            if fid is not None:
                frame_ids.add(fid)
        elif isinstance(obj, Demo) and obj.id is not None and obj not in session.new and obj not in session.deleted:
            demo_ids.add(obj.id)
    if frame_ids:
        # on the connection: a session query here would autoflush (recursively)
        rows = session.connection().execute(select(Frame.demo_id).where(Frame.id.in_(frame_ids)))
        demo_ids.update(r[0] for r in rows)


@event.listens_for(Session, "after_flush_postexec")
def _bump_demo_versions(session: Session, _flush: UOWTransaction) -> None:
    demo_ids = session.info.pop(_BUMP_KEY, None)
    if not demo_ids:
        return
    session.connection().execute(update(Demo).where(Demo.id.in_(demo_ids)).values(version=Demo.version + 1))
    for obj in list(session.identity_map.values()):
        if isinstance(obj, Demo) and obj.id in demo_ids:
            session.expire(obj, ["version"])


@event.listens_for(Session, "after_soft_rollback")
def _forget_changed_demos(session: Session, _previous: object) -> None:
    session.info.pop(_BUMP_KEY, None)
