"""The viewer itself: what is selected, and the GUI callbacks that show it.

:class:`Viewer` keeps the selection (demo, trajectory, warp, frame, step), refreshes the dropdowns from
the database, and hands the drawing to its layers: :class:`~server.viewer.demo_layer.DemoLayer` (a
demo frame's cloud, an extracted trajectory), :class:`~server.viewer.warp_layer.WarpLayer` (the live
cloud, the warped paths) and :class:`~server.viewer.robot.RobotLayer` (grasps, the Panda along the
run's joint path). Marking a frame bad or good is written to the database
(:meth:`ViewerData.toggle_bad <server.viewer.data.ViewerData.toggle_bad>`).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from server.viewer.controls import Controls, option_id
from server.viewer.data import ViewerData, WarpScene
from server.viewer.demo_layer import DemoLayer
from server.viewer.robot import RobotLayer
from server.viewer.scene import NONE, InitialCamera, SceneNodes
from server.viewer.warp_layer import WarpLayer
from storage.blobs import BlobStore
from storage.db import Database

__all__ = ["Selection", "Viewer"]

log = logging.getLogger(__name__)


@dataclass
class Selection:
    demo_id: int | None = None
    trajectory_id: int | None = None
    warp_id: int | None = None
    frame: int = 0
    step: int = 0


class Viewer:
    """The viewer of one viser server; ``nodes`` maps the names of the scene nodes shown to their handles."""

    def __init__(self, server: viser.ViserServer, db: Database, blobs: BlobStore, nodes: dict[str, Any]) -> None:
        self.server = server
        self.nodes = nodes
        self.data = ViewerData(db, blobs)
        self.sel = Selection()
        self.lock = threading.RLock()
        self._num_frames = 0
        self._signature: tuple[Any, ...] | None = None
        self._reloading = threading.Lock()
        scene_nodes = self.scene_nodes = SceneNodes(server, nodes)
        camera = InitialCamera(server)
        self.demo_layer = DemoLayer(self.data, scene_nodes, camera)
        self.warp_layer = WarpLayer(scene_nodes, camera)
        self.robot = RobotLayer(scene_nodes)
        server.scene.set_up_direction("-y")
        self.controls = Controls(server.gui)
        self._connect_controls()
        self.reload_lists()
        server.on_client_connect(self._on_connect)

    def _on_connect(self, _client: Any) -> None:
        """A browser opened the viewer: pick up demos, trajectories and warps stored since.

        Done on a thread of its own: viser's connection handler must return before the client's
        messages (its camera among them) are processed.
        """

        if self._reloading.locked():
            return  # one reload at a time; it reads the newest state anyway

        def reload() -> None:
            with self._reloading:
                try:
                    self.reload_lists(only_if_changed=True)
                except Exception:  # never let a database hiccup kill the viewer
                    log.exception("viewer: reloading the lists failed")

        threading.Thread(target=reload, name="viewer-reload", daemon=True).start()

    def _connect_controls(self) -> None:
        c = self.controls
        guarded = c.guarded
        c.demo.on_update(guarded(lambda: self.show_demo(option_id(c.demo.value), None)))
        c.trajectory.on_update(guarded(lambda: self.show_demo(self.sel.demo_id, option_id(c.trajectory.value))))
        c.warp.on_update(guarded(self._on_warp))
        c.reload.on_click(guarded(self.reload_lists))
        c.frame.on_update(guarded(lambda: self.set_frame(int(c.frame.value))))
        c.prev.on_click(guarded(lambda: self.set_frame(self.sel.frame - 1)))
        c.next.on_click(guarded(lambda: self.set_frame(self.sel.frame + 1)))
        c.bad.on_click(guarded(lambda: (self.toggle_bad(), None)[1]))
        c.step.on_update(guarded(lambda: self.set_step(int(c.step.value))))
        c.frames_visible.on_update(guarded(self._apply_visibility))
        c.hand_visible.on_update(guarded(self._apply_visibility))
        c.plan_time.on_update(guarded(lambda: self.show_robot_at(int(c.plan_time.value))))

    # ---------------------------------------------------------------- data lists ---------------
    def reload_lists(self, *, only_if_changed: bool = False) -> None:
        """Refresh the dropdowns from the database and show the selected demo again.

        ``only_if_changed``: skip redrawing when no demo, trajectory or warp was added or removed since.
        """
        with self.lock:
            demos, signature = self.data.demos()
        if only_if_changed and signature == self._signature:
            return
        self._signature = signature
        options = [f"{i}: {n}" for i, n in demos]
        if demos and self.sel.demo_id not in [i for i, _ in demos]:
            self.sel.demo_id, self.sel.trajectory_id = demos[-1][0], None
        if not demos:
            self.sel.demo_id = None
        current = next((o for o in options if option_id(o) == self.sel.demo_id), options[-1] if options else NONE)
        self.controls.set_options(self.controls.demo, options, current)
        if self.sel.demo_id is not None:
            self.show_demo(self.sel.demo_id, self.sel.trajectory_id)

    def _on_warp(self) -> None:
        wid = option_id(self.controls.warp.value)
        if wid is None:
            self.show_demo(self.sel.demo_id, self.sel.trajectory_id)
        else:
            self.show_warp(wid)

    # ---------------------------------------------------------------- demo ---------------------
    def show_demo(self, demo_id: int | None, trajectory_id: int | None) -> None:
        """Show the demo (its start frame) and ``trajectory_id`` (default: its latest trajectory)."""
        c = self.controls
        with self.lock:
            for prefix in ("/warp", "/live", "/robot", "/grasps"):
                self.scene_nodes.clear(prefix)
            self.sel.warp_id = None
            if demo_id is None:
                self.scene_nodes.clear("/demo")
                self.scene_nodes.clear("/traj")
                return
            info = self.data.demo(demo_id)
            if info is None:
                self._set_status(f"Demo {demo_id} no longer exists.")
                return
            self._num_frames, name = info
            self.sel.demo_id = demo_id
            topts = self.data.trajectory_options(demo_id)
            if trajectory_id is None and topts and self.sel.trajectory_id is None:
                trajectory_id = option_id(topts[-1])
            if trajectory_id is not None and trajectory_id not in [option_id(o) for o in topts]:
                trajectory_id = option_id(topts[-1]) if topts else None
            self.sel.trajectory_id = trajectory_id
            c.set_options(c.trajectory, topts, next((o for o in topts if option_id(o) == trajectory_id), NONE))
            c.set_options(c.warp, [NONE, *self.data.warp_options(trajectory_id)], NONE)
            if trajectory_id is None:
                self.demo_layer.clear()
                c.slider(c.step, 1, 0)
            elif steps := self.demo_layer.load(demo_id, trajectory_id):
                c.slider(c.step, steps, 0)
                self.sel.step = 0
            doc = self.demo_layer.doc
            start = int(doc["start_frame"]) if doc else 0
            c.slider(c.frame, self._num_frames, start)
            c.info.content = self.demo_layer.summary(name, trajectory_id)
            self.set_frame(start)
            self.demo_layer.show_trajectory()
            self.set_step(self.sel.step)

    def set_step(self, step: int) -> None:
        """Show step ``step`` of the trajectory (or of the warp) shown, and its sampled frame."""
        with self.lock:
            if self.sel.warp_id is not None:
                self._show_warp_step(step)
                return
            shown = self.demo_layer.show_step(step)
            if shown is None:
                return
            self.sel.step, frame = shown
            self.controls.set_quietly(self.controls.step, "value", self.sel.step)
            if frame != self.sel.frame:
                self.set_frame(frame)
            self._apply_visibility()

    def _apply_visibility(self) -> None:
        for name, h in self.nodes.items():
            if name in ("/traj/frames", "/traj/current", "/warp/frames"):
                h.visible = bool(self.controls.frames_visible.value)
            if name.endswith("/hand") or name.endswith("/hand_path"):
                h.visible = bool(self.controls.hand_visible.value)

    def set_frame(self, index: int) -> None:
        """Select frame ``index`` (clipped) of the demo; its cloud unless a warp is shown."""
        with self.lock:
            if self.sel.demo_id is None or self._num_frames == 0:
                return
            index = int(np.clip(index, 0, self._num_frames - 1))
            self.sel.frame = index
            self.controls.set_quietly(self.controls.frame, "value", index)
            if self.sel.warp_id is None:
                self.demo_layer.show_cloud(self.sel.demo_id, index)
            self._update_status()

    def _update_status(self) -> None:
        if self.sel.demo_id is None:
            return self._set_status("No demonstration selected.")
        bad = self.data.frame_bad(self.sel.demo_id, self.sel.frame)
        doc = self.demo_layer.doc
        sampled = doc is not None and self.sel.frame in doc["frames"]
        self._set_status(
            f"Frame **{self.sel.frame}** / {self._num_frames - 1}: "
            + ("**bad** (excluded)" if bad else "good")
            + (" · sampled" if sampled else "")
        )

    def _set_status(self, text: str) -> None:
        self.controls.status.content = text

    def toggle_bad(self) -> bool:
        """Flip the ``bad`` flag of the selected frame in the database; returns the new value."""
        with self.lock:
            if self.sel.demo_id is None:
                raise LookupError("no demonstration selected")
            value = self.data.toggle_bad(self.sel.demo_id, self.sel.frame)
            self._update_status()
            return value

    # ---------------------------------------------------------------- warp ---------------------
    def show_warp(self, warp_id: int) -> None:
        """Show the warp result onto its live scene, and its latest run's grasps and Panda."""
        c = self.controls
        with self.lock:
            ws = self.data.warp_scene(warp_id)
            if ws is None:
                self._set_status(f"Warp {warp_id} no longer exists.")
                return
            self.sel.warp_id = warp_id
            self._sync_warp_dropdown(ws)
            for prefix in ("/demo", "/traj", "/live", "/warp", "/grasps", "/robot"):
                self.scene_nodes.clear(prefix)
            steps = self.warp_layer.show(ws)
            if steps is not None:
                c.slider(c.step, steps, 0)
            T_cam_base = self.robot.simulated_base(ws.sim_key)
            self.robot.show_grasps(ws.run_doc, T_cam_base)
            c.robot_info.content = self.robot.load(ws.run_doc, T_cam_base)
            c.slider(c.plan_time, max(1, self.robot.num_samples), 0)
            self.show_robot_at(0)
            c.info.content = self.warp_layer.summary(ws)
            self._show_warp_step(0)

    def _sync_warp_dropdown(self, warp: WarpScene) -> None:
        """Show ``warp`` as selected in the dropdowns (also when chosen from code, not the GUI)."""
        c = self.controls
        demo_id = warp.demo_id
        if demo_id is not None and demo_id != self.sel.demo_id:
            self.sel.demo_id = demo_id
            c.set_options(
                c.demo,
                list(c.demo.options),
                next((o for o in c.demo.options if option_id(o) == demo_id), c.demo.value),
            )
        self.sel.trajectory_id = warp.trajectory_id
        topts = self.data.trajectory_options(demo_id) if demo_id is not None else []
        c.set_options(c.trajectory, topts, next((o for o in topts if option_id(o) == warp.trajectory_id), NONE))
        wopts = [NONE, *self.data.warp_options(warp.trajectory_id)]
        c.set_options(c.warp, wopts, next((o for o in wopts if option_id(o) == warp.warp_id), NONE))

    def _show_warp_step(self, step: int) -> None:
        shown = self.warp_layer.show_step(step)
        if shown is None:
            return
        self.sel.step = shown
        self.controls.set_quietly(self.controls.step, "value", shown)
        self._apply_visibility()

    def show_robot_at(self, k: int) -> None:
        """Place the Panda at waypoint ``k`` of the shown run's joint trajectory."""
        text = self.robot.show_at(k)
        if text is not None:
            self.controls.robot_info.content = text
