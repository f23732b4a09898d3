"""Pydantic request/response schemas of the REST API (apart from the ORM models)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from ditto_core.documents import IntrinsicsDoc
from storage.models import JobKind, JobStatus

__all__ = [
    "IntrinsicsPublic",
    "DemoPublic",
    "DemoUpdate",
    "FramePublic",
    "FrameUpdate",
    "MaskInfo",
    "PointPrompt",
    "SegmentRequest",
    "ExtractRequest",
    "TrajectoryPublic",
    "TaskPublic",
    "LiveCreate",
    "LivePublic",
    "WarpRequest",
    "WarpPublic",
    "RunCreate",
    "RunPublic",
    "JobPublic",
    "Health",
    "ViewerInfo",
]

MaskKindName = Literal["object", "secondary", "hand"]
FrameIndex = Annotated[int, Field(ge=0, le=2**62)]


class _Public(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class IntrinsicsPublic(IntrinsicsDoc):
    """Pinhole intrinsics in pixels, as in the TRAJ/WARPED documents (read from a Demo or LiveScene row)."""

    model_config = ConfigDict(from_attributes=True, extra="forbid")


class DemoPublic(_Public):
    id: int
    name: str
    task: str | None
    layout: str
    is_sample: bool
    num_frames: int
    t_start: int | None
    t_stop: int | None
    intrinsics: IntrinsicsPublic
    bad_frames: list[int]
    mask_counts: dict[str, int] = Field(description="frames with a mask, per kind")
    created_at: datetime


class DemoUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(default=None, min_length=1, max_length=200)
    task: str | None = Field(default=None, max_length=100)
    t_start: int | None = Field(default=None, ge=0, le=2**62)
    t_stop: int | None = Field(default=None, ge=0, le=2**62)


class MaskInfo(_Public):
    kind: MaskKindName
    source: Literal["auto", "prompt", "imported", "edited"]
    url: str


class FramePublic(_Public):
    index: int
    bad: bool
    rgb_url: str
    depth_url: str
    thumbnail_url: str
    masks: list[MaskInfo]


class FrameUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    bad: bool


class PointPrompt(BaseModel):
    """A click on frame ``frame``: pixel (x, y), positive or negative, for one mask kind."""

    model_config = ConfigDict(extra="forbid")
    frame: int = Field(ge=0, le=2**62)
    kind: Literal["object", "secondary"] = "object"
    x: float = Field(ge=0)
    y: float = Field(ge=0)
    positive: bool = True


class BoxPrompt(BaseModel):
    model_config = ConfigDict(extra="forbid")
    frame: int = Field(ge=0, le=2**62)
    kind: Literal["object", "secondary"] = "object"
    box: list[float] = Field(min_length=4, max_length=4, description="x0, y0, x1, y1 pixels (corners in any order)")

    @field_validator("box")
    @classmethod
    def _ordered(cls, box: list[float]) -> list[float]:
        """Corners in any order (a drag up-left) -> (min x, min y, max x, max y), as ``ditto segment --box``."""
        x0, y0, x1, y1 = box
        return [min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)]


class SegmentRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    points: list[PointPrompt] = Field(default_factory=list)
    boxes: list[BoxPrompt] = Field(default_factory=list)
    frames: list[Annotated[int, Field(ge=0, le=2**62)]] | None = Field(
        default=None, description="only write masks of these frames (all if omitted)"
    )
    options: dict[str, Any] = Field(default_factory=dict, description="fields of ditto_core.segment's config")


class ExtractRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    method: str = Field(default="dis", max_length=64, description="correspondence spec, as `ditto extract --method`")
    options: dict[str, Any] = Field(default_factory=dict, description="fields of ditto_core.trajectory.ExtractConfig")


class TrajectoryPublic(_Public):
    id: int
    demo_id: int
    method: str
    config: dict[str, Any]
    metrics: dict[str, Any]
    document: dict[str, Any] = Field(description="the TRAJ document (ditto_core.documents.TrajDocument)")
    created_at: datetime


class TaskPublic(BaseModel):
    """A DITTO-Sim task a simulated live scene can be generated for (``ditto_core.scenes.TASKS``)."""

    name: str
    description: str


class LiveCreate(BaseModel):
    """Generate a simulated live scene (the alternative to uploading an observation)."""

    model_config = ConfigDict(extra="forbid")
    task: str = Field(min_length=1, max_length=100)
    seed: int = Field(default=0, ge=0, le=2**31 - 1)
    width: int = Field(default=640, ge=32, le=1920)
    height: int = Field(default=480, ge=32, le=1440)


class LivePublic(_Public):
    id: int
    name: str
    source: Literal["upload", "simulated"]
    task: str | None
    seed: int | None
    intrinsics: IntrinsicsPublic
    rgb_url: str
    depth_url: str
    thumbnail_url: str
    created_at: datetime


class WarpRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    live_id: int = Field(ge=0, le=2**62)
    method: str = Field(default="xfeat", max_length=64, description="correspondence spec, e.g. xfeat, xfeat+detect")
    live_frame: int = Field(default=0, ge=0)
    options: dict[str, Any] = Field(default_factory=dict, description="fields of ditto_core.warp.WarpConfig")


class WarpPublic(_Public):
    id: int
    trajectory_id: int
    live_id: int = Field(ge=0, le=2**62)
    method: str
    config: dict[str, Any]
    document: dict[str, Any] = Field(description="the WARPED document (ditto_core.documents.WarpedDocument)")
    created_at: datetime


class RunCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    warp_id: int = Field(ge=0, le=2**62)


class RunPublic(_Public):
    id: int
    warp_id: int
    success: bool
    phases: dict[str, Any]
    metrics: dict[str, Any]
    document: dict[str, Any]
    video_url: str | None
    created_at: datetime


class JobPublic(_Public):
    id: int
    kind: JobKind
    status: JobStatus
    progress: float
    stage: str
    error: str | None
    result_url: str | None
    params: dict[str, Any]
    attempts: int
    worker: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class Health(BaseModel):
    status: Literal["ok"]
    database: bool
    job_backend: str
    version: str


class ViewerInfo(BaseModel):
    url: str | None
