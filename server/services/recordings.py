"""Rebuilding core ``Recording`` objects from the database + blob store (what jobs hand to the core)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from ditto_core.camera import Intrinsics
from ditto_core.recording import MaskKind, Recording, TimeSteps
from server.services import media
from server.services.lookup import get_or_404
from storage.blobs import BlobStore
from storage.models import CameraColumns, Demo, Frame, LiveScene, Mask

__all__ = ["demo_recording", "live_recording", "bad_frames", "row_intrinsics", "set_row_intrinsics"]


def row_intrinsics(row: CameraColumns) -> Intrinsics:
    """The camera intrinsics a demo or live-scene row stores."""
    return Intrinsics(row.fx, row.fy, row.cx, row.cy, row.width, row.height)


def set_row_intrinsics(row: CameraColumns, K: Intrinsics) -> None:
    """Store ``K`` in the camera columns of a demo or live-scene row."""
    row.width, row.height, row.fx, row.fy, row.cx, row.cy = K.width, K.height, K.fx, K.fy, K.cx, K.cy


def demo_recording(session: Session, demo_id: int, *, blobs: BlobStore) -> Recording:
    """The demo as a lazily loading :class:`Recording` (frames decoded from blobs on access)."""
    demo = get_or_404(session, Demo, demo_id, "demo")
    frames = list(
        session.execute(
            select(Frame.id, Frame.index, Frame.rgb_sha, Frame.depth_sha).where(Frame.demo_id == demo_id)
        ).tuples()
    )
    frames.sort(key=lambda r: r[1])
    by_id = {fid: idx for fid, idx, _, _ in frames}
    rgb = {idx: r for _, idx, r, _ in frames}
    depth = {idx: d for _, idx, _, d in frames}
    masks: dict[tuple[MaskKind, int], str] = {}
    for fid, kind, sha in session.execute(
        select(Mask.frame_id, Mask.kind, Mask.sha)
        .join(Frame, Mask.frame_id == Frame.id)
        .where(Frame.demo_id == demo_id)
    ).tuples():
        masks[(MaskKind(kind), by_id[fid])] = sha
    shape = (demo.height, demo.width)

    @lru_cache(maxsize=64)
    def load_rgb(i: int) -> np.ndarray:
        return media.decode_rgb(blobs.read(rgb[i]))

    @lru_cache(maxsize=64)
    def load_depth(i: int) -> np.ndarray:
        return media.decode_depth(blobs.read(depth[i]))

    @lru_cache(maxsize=192)
    def _mask(kind: MaskKind, i: int) -> np.ndarray | None:
        sha = masks.get((kind, i))
        return None if sha is None else media.decode_mask(blobs.read(sha), shape)

    def load_mask(kind: MaskKind, i: int) -> np.ndarray | None:
        # the core asks for the same masks several times per step: decode each once
        m = _mask(MaskKind(kind), int(i))
        return None if m is None else m.copy()

    redirect = {int(k): int(v) for k, v in (demo.redirect or {}).items()}
    return Recording(
        intrinsics=row_intrinsics(demo),
        num_frames=len(frames),
        time_steps=TimeSteps(t_start=demo.t_start, t_stop=demo.t_stop, redirect=redirect),
        load_rgb=lambda i: load_rgb(i).copy(),
        load_depth=lambda i: load_depth(i).copy(),
        load_mask=load_mask,
        source=f"demo {demo_id} ({demo.name})",
        layout="studio",
    )


def live_recording(session: Session, live_id: int, *, blobs: BlobStore) -> Recording:
    live = get_or_404(session, LiveScene, live_id, "live scene")
    rgb = media.decode_rgb(blobs.read(live.rgb_sha))
    depth = media.decode_depth(blobs.read(live.depth_sha))
    return Recording.from_arrays(
        rgb[None], depth[None], row_intrinsics(live), source=f"live scene {live_id}", layout="studio"
    )


def bad_frames(session: Session, demo_id: int) -> list[int]:
    return list(session.scalars(select(Frame.index).where(Frame.demo_id == demo_id, Frame.bad).order_by(Frame.index)))
