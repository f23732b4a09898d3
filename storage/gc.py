"""Garbage collection of blobs that no row references any more."""

from __future__ import annotations

from collections.abc import Iterable

from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.blobs import BlobStore
from storage.models import BLOB_COLUMNS

__all__ = ["referenced", "delete_unreferenced", "schedule_gc"]


def referenced(session: Session, shas: Iterable[str]) -> set[str]:
    """The subset of ``shas`` that some blob column still references."""
    wanted = sorted(set(shas))
    found: set[str] = set()
    for start in range(0, len(wanted), 500):
        chunk = wanted[start : start + 500]
        for col in BLOB_COLUMNS:
            found.update(v for v in session.scalars(select(col).where(col.in_(chunk)).distinct()) if v)
    return found


def delete_unreferenced(session: Session, blobs: BlobStore, shas: Iterable[str]) -> int:
    """Delete those of ``shas`` that are unreferenced; returns how many blobs were removed."""
    cand = {s for s in shas if s}
    keep = referenced(session, cand)
    return sum(blobs.delete(s) for s in cand - keep)


def schedule_gc(session: Session, shas: Iterable[str]) -> None:
    """Collect ``shas`` once ``session`` commits (see :class:`storage.db.Database`); dropped on rollback."""
    session.info.setdefault("gc", set()).update(s for s in shas if s)
