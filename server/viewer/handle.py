"""Starting the 3D viewer, and the handle the API process (and the tests) control it with."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import viser

from server.settings import Settings
from server.viewer.app import Selection, Viewer
from storage.blobs import BlobStore
from storage.db import Database

__all__ = ["ViewerHandle", "start_viewer"]


@dataclass
class ViewerHandle:
    """A running viewer. ``nodes`` maps scene node names to their viser handles (what is shown now)."""

    server: viser.ViserServer
    host: str
    port: int
    url: str
    nodes: dict[str, Any] = field(default_factory=dict)
    _viewer: Viewer | None = None

    def stop(self) -> None:
        """Stop the viser server (its port is freed)."""
        self.server.stop()

    # Programmatic control (the GUI calls the same methods; tests and the API may too).
    def show_demo(self, demo_id: int, trajectory_id: int | None = None) -> None:
        assert self._viewer is not None
        self._viewer.show_demo(demo_id, trajectory_id)

    def show_warp(self, warp_id: int) -> None:
        assert self._viewer is not None
        self._viewer.show_warp(warp_id)

    def set_frame(self, index: int) -> None:
        assert self._viewer is not None
        self._viewer.set_frame(index)

    def set_step(self, step: int) -> None:
        assert self._viewer is not None
        self._viewer.set_step(step)

    def toggle_bad(self) -> bool:
        """Flip the ``bad`` flag of the current frame in the database; returns the new value."""
        assert self._viewer is not None
        return self._viewer.toggle_bad()

    def set_plan_time(self, k: int) -> None:
        """Place the Panda at waypoint ``k`` of the shown run's joint trajectory."""
        assert self._viewer is not None
        self._viewer.show_robot_at(k)

    def reload(self) -> None:
        assert self._viewer is not None
        self._viewer.reload_lists()

    @property
    def selection(self) -> Selection:
        assert self._viewer is not None
        return self._viewer.sel


def start_viewer(*, settings: Settings, host: str = "127.0.0.1", port: int = 8080) -> ViewerHandle:
    """Start the viser viewer in this process (its own threads) and return its handle.

    ``settings`` locates the database and the blob store; ``host``/``port`` are where viser listens
    (``port=0`` is not supported by viser: pick a free port).
    """
    db = Database(settings.resolved_database_url)
    blobs = BlobStore(settings.blob_dir, fsync=settings.blob_fsync)
    server = viser.ViserServer(host=host, port=port, label="DITTO Studio", verbose=False)
    nodes: dict[str, Any] = {}
    real_port = server.get_port()
    handle = ViewerHandle(server=server, host=host, port=real_port, url=f"http://{host}:{real_port}", nodes=nodes)
    try:
        handle._viewer = Viewer(server, db, blobs, nodes)
    except Exception:
        server.stop()
        raise
    return handle
