"""``/healthz`` and ``/viewer``."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import text

from server import schemas
from server.api.deps import StateDep

router = APIRouter(tags=["meta"])


async def _health(state: StateDep) -> schemas.Health:
    def _ping() -> bool:
        try:
            with state.db.read() as s:
                s.execute(text("SELECT 1"))
            return True
        except Exception:
            return False

    from server import __version__

    return schemas.Health(
        status="ok", database=await run_in_threadpool(_ping), job_backend=state.backend.name, version=__version__
    )


health_router = APIRouter(tags=["meta"])
health_router.add_api_route("/healthz", _health, methods=["GET"], response_model=schemas.Health)


@router.get("/viewer", response_model=schemas.ViewerInfo)
async def viewer(state: StateDep) -> schemas.ViewerInfo:
    """URL of the viser 3D viewer started by ``ditto serve`` (null when it is not running)."""
    return schemas.ViewerInfo(url=state.viewer_url)
