"""A thin ASGI shortcut for the two hottest reads: ``GET /api/v1/demos/{id}`` and frame thumbnails.

FastAPI's routing and dependency resolution cost about 0.25 ms per request -- more than the cached
answer itself (one single-row query). This middleware answers exactly those two GETs when it can do
so *successfully*, with the same service calls (:func:`server.services.demos.demo_json`,
:func:`~server.services.demos.frame_thumbnail`) and the same headers (ETag, Cache-Control, 304) as
the routes in ``server/api/routes/demos.py``. Everything else -- another method or path, an id out of
range, a missing or unexpected token, a 404, any error -- goes on to the FastAPI app unchanged, so the
routes stay the single source of status codes and ``detail`` texts (and of the OpenAPI schema).
Disabled with ``DITTO_HOT_PATH=false``.
"""

from __future__ import annotations

import hmac
import logging
import re
from typing import Any
from urllib.parse import parse_qs

from server.api.deps import MAX_ID
from server.api.routes._blobs import IMMUTABLE, REVALIDATE
from server.services import demos as svc
from server.services.cache import Cached, etag_matches

__all__ = ["HotPathMiddleware"]

log = logging.getLogger(__name__)

_DEMO = re.compile(r"/api/v1/demos/(\d{1,19})")
_THUMB = re.compile(r"/api/v1/demos/(\d{1,19})/frames/(\d{1,19})/thumbnail")
Scope = dict[str, Any]


class HotPathMiddleware:
    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope["method"] != "GET":
            await self.app(scope, receive, send)
            return
        answer = self._answer(scope)
        if answer is None:
            await self.app(scope, receive, send)
            return
        status, headers, body = answer
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})

    def _answer(self, scope: Scope) -> tuple[int, list[tuple[bytes, bytes]], bytes] | None:
        path: str = scope["path"]
        m_demo = _DEMO.fullmatch(path)
        m_thumb = None if m_demo else _THUMB.fullmatch(path)
        if m_demo is None and m_thumb is None:
            return None
        state = scope["app"].state.ditto
        auth: list[bytes] = []
        if_none_match: bytes | None = None
        for name, value in scope["headers"]:
            if name == b"authorization":
                auth.append(value)
            elif name == b"if-none-match" and if_none_match is None:  # the first, as Starlette reads it
                if_none_match = value
        if not _authorised(state.settings.api_token, auth, scope.get("query_string", b"")):
            return None  # the route answers 401 with its message
        try:
            if m_demo is not None:
                demo_id = int(m_demo.group(1))
                if demo_id > MAX_ID:
                    return None
                item = svc.demo_json(state.db, state.cache, demo_id)
                media, cache_control = b"application/json", REVALIDATE
            else:
                assert m_thumb is not None
                demo_id, index = int(m_thumb.group(1)), int(m_thumb.group(2))
                if demo_id > MAX_ID or index > MAX_ID:
                    return None
                item = svc.frame_thumbnail(state.db, state.blobs, state.cache, demo_id, index)
                media, cache_control = b"image/jpeg", IMMUTABLE
        except Exception:  # 404s and anything unexpected: the route produces the answer
            return None
        return _response(item, media, cache_control.encode(), if_none_match)


def _authorised(expected: str | None, auth: list[bytes], query: bytes) -> bool:
    """True only where ``require_token`` surely accepts: no token configured, one ``Authorization:
    Bearer <token>`` header, or no Authorization header and one ``?token=<token>``."""
    if not expected:
        return True
    if len(auth) > 1:
        return False
    if auth:
        scheme, _, given = auth[0].decode("latin-1").partition(" ")
        return scheme.lower() == "bearer" and hmac.compare_digest(given.encode(), expected.encode())
    tokens = parse_qs(query.decode("latin-1")).get("token", []) if query else []
    return len(tokens) == 1 and hmac.compare_digest(tokens[0].encode(), expected.encode())


def _response(
    item: Cached, media: bytes, cache_control: bytes, if_none_match: bytes | None
) -> tuple[int, list[tuple[bytes, bytes]], bytes]:
    etag = item.etag.encode()
    if etag_matches(if_none_match.decode("latin-1") if if_none_match else None, item.etag):
        return 304, [(b"etag", etag), (b"cache-control", cache_control)], b""
    return (
        200,
        [
            (b"content-length", str(len(item.body)).encode()),
            (b"content-type", media),
            (b"etag", etag),
            (b"cache-control", cache_control),
        ],
        item.body,
    )
