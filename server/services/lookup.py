"""Fetching one row by id, or the API's 404 with the message every route uses."""

from __future__ import annotations

from typing import TypeVar

from sqlalchemy.orm import Session

from server.errors import NotFound

__all__ = ["get_or_404"]

RowT = TypeVar("RowT")


def get_or_404(session: Session, model: type[RowT], row_id: int, what: str) -> RowT:
    """The ``model`` row ``row_id``; :class:`NotFound` ``"<what> <id> not found"`` when there is none."""
    row = session.get(model, row_id)
    if row is None:
        raise NotFound(f"{what} {row_id} not found")
    return row
