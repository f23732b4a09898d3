"""Trajectories, live scenes, warp results and runs: reading them and starting their jobs."""

from __future__ import annotations

from sqlalchemy import ColumnElement, select
from sqlalchemy.orm import Session

from server import schemas
from server.errors import Conflict
from server.jobs.base import JobBackend
from server.services.jobs import create_job
from server.services.lookup import get_or_404
from storage.gc import schedule_gc
from storage.models import Job, JobKind, LiveScene, LiveSource, Run, Trajectory, WarpResult

__all__ = [
    "get_trajectory",
    "trajectory_public",
    "trajectories_of",
    "get_live",
    "live_public",
    "list_live",
    "get_warp",
    "warp_public",
    "get_run",
    "run_public",
    "list_runs",
    "start_warp",
    "start_run",
    "start_live_scene",
    "list_tasks",
    "run_videos",
    "delete_live",
]

API = "/api/v1"


def not_simulated(warp_id: int) -> str:
    """Why a run on warp ``warp_id`` cannot go: its live view is not a simulated scene."""
    return (
        f"warp result {warp_id} is on an uploaded live observation; running on the simulated Panda "
        "needs a simulated live scene (POST /api/v1/live with a task and seed)"
    )


def get_trajectory(session: Session, traj_id: int) -> Trajectory:
    return get_or_404(session, Trajectory, traj_id, "trajectory")


def trajectory_public(t: Trajectory) -> schemas.TrajectoryPublic:
    return schemas.TrajectoryPublic.model_validate(t)


def trajectories_of(session: Session, demo_id: int) -> list[schemas.TrajectoryPublic]:
    rows = session.scalars(select(Trajectory).where(Trajectory.demo_id == demo_id).order_by(Trajectory.id))
    return [trajectory_public(t) for t in rows]


def get_live(session: Session, live_id: int) -> LiveScene:
    return get_or_404(session, LiveScene, live_id, "live scene")


def live_public(live: LiveScene) -> schemas.LivePublic:
    base = f"{API}/live/{live.id}"
    return schemas.LivePublic(
        id=live.id,
        name=live.name,
        source=live.source,  # type: ignore[arg-type]
        task=live.task,
        seed=live.seed,
        intrinsics=schemas.IntrinsicsPublic.model_validate(live),
        rgb_url=f"{base}/rgb",
        depth_url=f"{base}/depth",
        thumbnail_url=f"{base}/thumbnail",
        created_at=live.created_at,
    )


def list_live(session: Session) -> list[schemas.LivePublic]:
    return [live_public(x) for x in session.scalars(select(LiveScene).order_by(LiveScene.id))]


def run_videos(session: Session, warps: ColumnElement[bool]) -> list[str]:
    """The video digests of the runs of the warp results matching ``warps`` (a condition on WarpResult)."""
    q = select(Run.video_sha).join(WarpResult, Run.warp_id == WarpResult.id).where(warps, Run.video_sha.is_not(None))
    return [v for v in session.scalars(q) if v]


def delete_live(session: Session, live_id: int) -> None:
    """Delete a live scene; its warps and their runs go by the database's cascade, its and their blobs after
    the commit when nothing else references them."""
    live = get_live(session, live_id)
    shas = [live.rgb_sha, live.depth_sha, live.thumb_sha, *run_videos(session, WarpResult.live_id == live_id)]
    session.delete(live)
    session.flush()
    schedule_gc(session, shas)


def get_warp(session: Session, warp_id: int) -> WarpResult:
    return get_or_404(session, WarpResult, warp_id, "warp result")


def warp_public(w: WarpResult) -> schemas.WarpPublic:
    return schemas.WarpPublic.model_validate(w)


def get_run(session: Session, run_id: int) -> Run:
    return get_or_404(session, Run, run_id, "run")


def run_public(r: Run) -> schemas.RunPublic:
    return schemas.RunPublic(
        id=r.id,
        warp_id=r.warp_id,
        success=r.success,
        phases=dict(r.phases or {}),
        metrics=dict(r.metrics or {}),
        document=dict(r.document or {}),
        video_url=f"{API}/runs/{r.id}/video" if r.video_sha else None,
        created_at=r.created_at,
    )


def list_runs(session: Session) -> list[schemas.RunPublic]:
    return [run_public(r) for r in session.scalars(select(Run).order_by(Run.id))]


def start_warp(session: Session, traj_id: int, body: schemas.WarpRequest, *, backend: JobBackend) -> Job:
    get_trajectory(session, traj_id)
    get_live(session, body.live_id)
    params = {"trajectory_id": traj_id, **body.model_dump(mode="json")}
    return create_job(session, backend=backend, kind=JobKind.WARP, params=params)


def start_run(session: Session, body: schemas.RunCreate, *, backend: JobBackend) -> Job:
    """A run job; refused (409) when the warp is on an uploaded live view: the robot runs in simulation."""
    warp = get_warp(session, body.warp_id)
    live = session.get(LiveScene, warp.live_id)
    if live is None or live.source != LiveSource.SIMULATED.value or not live.task:
        raise Conflict(not_simulated(body.warp_id))
    return create_job(session, backend=backend, kind=JobKind.RUN, params=body.model_dump(mode="json"))


def list_tasks() -> list[schemas.TaskPublic]:
    from ditto_core.scenes import TASK_DESCRIPTIONS, TASKS

    return [schemas.TaskPublic(name=t, description=TASK_DESCRIPTIONS[t]) for t in TASKS]


def start_live_scene(session: Session, body: schemas.LiveCreate, *, backend: JobBackend) -> Job:
    """A simulated live scene job; an unknown task is refused (InvalidConfig, 422) before any job exists."""
    from ditto_core.scenes import check_task

    check_task(body.task)
    return create_job(session, backend=backend, kind=JobKind.LIVE_SCENE, params=body.model_dump(mode="json"))
