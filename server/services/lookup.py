"""Fetching one row by id or one blob by digest, or the API's 404 with the message every route uses."""

from __future__ import annotations

from typing import TypeVar

from sqlalchemy.orm import Session

from server.errors import NotFound
from storage.blobs import BlobNotFound, BlobStore

__all__ = ["get_or_404", "read_blob_or_404"]

RowT = TypeVar("RowT")


def get_or_404(session: Session, model: type[RowT], row_id: int, what: str) -> RowT:
    """The ``model`` row ``row_id``; :class:`NotFound` ``"<what> <id> not found"`` when there is none."""
    row = session.get(model, row_id)
    if row is None:
        raise NotFound(f"{what} {row_id} not found")
    return row


def read_blob_or_404(blobs: BlobStore, sha: str) -> bytes:
    """The bytes of blob ``sha``; :class:`NotFound` when a row names a blob the store lacks."""
    try:
        return blobs.read(sha)
    except BlobNotFound:
        raise NotFound(f"blob {sha[:12]}… is missing from the blob store") from None
