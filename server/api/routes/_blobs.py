"""Serving blobs with strong ETags (content digests) and 304 answers."""

from __future__ import annotations

from fastapi import Request, Response

from server.services.cache import Cached, etag_matches
from server.services.lookup import read_blob_or_404
from storage.blobs import BlobStore

__all__ = ["blob_response", "cached_response", "IMAGE_RESPONSES", "IMMUTABLE", "REVALIDATE"]

IMMUTABLE = "private, max-age=86400, immutable"  # content-addressed: the URL's bytes never change
REVALIDATE = "no-cache"  # may change: the client revalidates with If-None-Match (304 when unchanged)

IMAGE_RESPONSES: dict[int | str, dict[str, object]] = {
    200: {"content": {"image/png": {}, "image/jpeg": {}}, "description": "the image"},
    404: {"description": "not found"},
}


def blob_response(
    request: Request,
    blobs: BlobStore,
    sha: str,
    media_type: str,
    *,
    immutable: bool = True,
    headers: dict[str, str] | None = None,
) -> Response:
    etag = f'"{sha}"'
    cache = IMMUTABLE if immutable else REVALIDATE
    hdrs = {"ETag": etag, "Cache-Control": cache, **(headers or {})}
    if etag_matches(request.headers.get("if-none-match"), etag):
        return Response(status_code=304, headers=hdrs)
    return Response(content=read_blob_or_404(blobs, sha), media_type=media_type, headers=hdrs)


def cached_response(request: Request, item: Cached, media_type: str, cache_control: str) -> Response:
    """A pre-serialised body with its ETag; 304 without a body when ``If-None-Match`` matches."""
    hdrs = {"ETag": item.etag, "Cache-Control": cache_control}
    if etag_matches(request.headers.get("if-none-match"), item.etag):
        return Response(status_code=304, headers=hdrs)
    return Response(content=item.body, media_type=media_type, headers=hdrs)
