"""Serving blobs with strong ETags (content digests) and 304 answers."""

from __future__ import annotations

from fastapi import Request, Response

from server.errors import NotFound
from storage.blobs import BlobNotFound, BlobStore

__all__ = ["blob_response", "IMAGE_RESPONSES"]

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
    cache = "private, max-age=86400, immutable" if immutable else "no-cache"
    hdrs = {"ETag": etag, "Cache-Control": cache, **(headers or {})}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=hdrs)
    try:
        data = blobs.read(sha)
    except BlobNotFound:
        raise NotFound(f"blob {sha[:12]}… is missing from the blob store") from None
    return Response(content=data, media_type=media_type, headers=hdrs)
