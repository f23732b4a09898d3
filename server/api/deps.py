"""Request dependencies (``Annotated`` aliases) and the application state they read."""

from __future__ import annotations

import hmac
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from server.errors import Unauthorized
from server.jobs.base import JobBackend
from server.services.cache import BodyCache
from server.settings import Settings
from storage.blobs import BlobStore
from storage.db import Database

__all__ = [
    "Id",
    "Index",
    "Offset",
    "Limit",
    "AppState",
    "StateDep",
    "SettingsDep",
    "SessionDep",
    "ReadSessionDep",
    "BlobsDep",
    "BackendDep",
    "require_token",
]


MAX_ID = 2**62  # ids and indices beyond this cannot be stored in a 64-bit integer column anyway
Id = Annotated[int, Path(ge=0, le=MAX_ID)]
Index = Annotated[int, Path(ge=0, le=MAX_ID, description="frame index")]
Offset = Annotated[int, Query(ge=0, le=MAX_ID)]
Limit = Annotated[int, Query(ge=1, le=1000)]


@dataclass
class AppState:
    settings: Settings
    db: Database
    blobs: BlobStore
    backend: JobBackend
    cache: BodyCache
    viewer_url: str | None = None


# The trivial dependencies are ``async``: a sync dependency costs a thread-pool round trip per request.
async def get_state(request: Request) -> AppState:
    state: AppState = request.app.state.ditto
    return state


StateDep = Annotated[AppState, Depends(get_state)]


async def get_settings_dep(state: StateDep) -> Settings:
    return state.settings


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]

_WRITE_METHODS = {"POST", "PUT", "PATCH", "DELETE"}


def get_session(request: Request, state: StateDep) -> Iterator[Session]:
    """One session per request; mutating methods take the write lock up front and commit on success
    (before the response is sent: ``scope="function"``)."""
    session = state.db.session(write=request.method in _WRITE_METHODS)
    try:
        yield session
        session.commit()
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()


SessionDep = Annotated[Session, Depends(get_session, scope="function")]


async def get_read_session(state: StateDep) -> AsyncIterator[Session]:
    """A read-only session for the hot ``async`` GET routes: SQLite reads in WAL mode never wait for
    writers and take well under a millisecond, so they run on the event loop (no thread hop)."""
    session = state.db.session(write=False)
    try:
        yield session
    finally:
        session.close()


ReadSessionDep = Annotated[Session, Depends(get_read_session, scope="function")]


async def get_blobs(state: StateDep) -> BlobStore:
    return state.blobs


BlobsDep = Annotated[BlobStore, Depends(get_blobs)]


async def get_backend(state: StateDep) -> JobBackend:
    return state.backend


BackendDep = Annotated[JobBackend, Depends(get_backend)]

_bearer = HTTPBearer(auto_error=False, description="required when DITTO_API_TOKEN is set")


async def require_token(
    request: Request,
    state: StateDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """With ``DITTO_API_TOKEN`` set: ``Authorization: Bearer <token>`` (or ``?token=`` for <img>/EventSource)."""
    expected = state.settings.api_token
    if not expected:
        return
    given = credentials.credentials if credentials is not None else request.query_params.get("token", "")
    if not hmac.compare_digest(given.encode(), expected.encode()):
        raise Unauthorized("missing or invalid bearer token (send 'Authorization: Bearer <DITTO_API_TOKEN>')")
