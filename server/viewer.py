"""The 3D viewer: a viser server inside the API process, on its own port.

It reads the database and the blob store through ``storage`` and shows, in the camera frame of the
recording (OpenCV axes, so the scene's up direction is ``-y``):

- a demonstration: the point cloud of the selected frame in colour (the start frame first), mask
  pixels tinted (object blue, secondary amber, hand magenta); for an extracted trajectory the
  object's points moved along it, the object's coordinate frames at every sampled frame, the path
  of its origin and the hand position (TRAJ ``hand_in_object``);
- a warp result: the live point cloud, the object-anchored, secondary-anchored and blended paths
  (blue, amber, green), the demo object's points carried along the blended path, the warped hand;
  from the latest run of that warp (when its document stores them) the grasp candidates, the chosen
  grasp and the Panda along the joint trajectory with a time slider.

GUI controls select the demo/trajectory/warp, step through frames and trajectory steps, and mark the
current frame bad or good -- written to the database, so the web page shows it after a reload.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser

from server.settings import Settings
from server.viewer_data import ViewerData, WarpScene
from server.viewer_robot import RobotLayer, poses
from server.viewer_scene import COLORS, NONE, SceneNodes, subsample, wxyz_pos
from storage.blobs import BlobStore
from storage.db import Database

__all__ = ["ViewerHandle", "start_viewer", "COLORS"]

log = logging.getLogger(__name__)


@dataclass
class _Selection:
    demo_id: int | None = None
    trajectory_id: int | None = None
    warp_id: int | None = None
    frame: int = 0
    step: int = 0


@dataclass
class ViewerHandle:
    """A running viewer. ``nodes`` maps scene node names to their viser handles (what is shown now)."""

    server: viser.ViserServer
    host: str
    port: int
    url: str
    nodes: dict[str, Any] = field(default_factory=dict)
    _viewer: _Viewer | None = None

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
        self._viewer._show_robot_at(k)

    def reload(self) -> None:
        assert self._viewer is not None
        self._viewer.reload_lists()

    @property
    def selection(self) -> _Selection:
        assert self._viewer is not None
        return self._viewer.sel


class _Viewer:
    def __init__(self, server: viser.ViserServer, db: Database, blobs: BlobStore, nodes: dict[str, Any]) -> None:
        self.server = server
        self.db = db
        self.blobs = blobs
        self.nodes = nodes
        self.data = ViewerData(db, blobs)
        self.sel = _Selection()
        self.lock = threading.RLock()
        self._quiet = False  # set while the code itself changes GUI values
        self._traj_doc: dict[str, Any] | None = None
        self._object_points: np.ndarray | None = None  # (N, 3) demo camera frame at frames[0]
        self._num_frames = 0
        self._warp_doc: dict[str, Any] = {}
        self._aimed = False
        self._signature: tuple[Any, ...] | None = None
        self._reloading = threading.Lock()
        self.scene_nodes = SceneNodes(server, nodes)
        self.robot = RobotLayer(self.scene_nodes)
        server.scene.set_up_direction("-y")
        self._build_gui()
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

    # ---------------------------------------------------------------- GUI ----------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Data"):
            self.g_demo = gui.add_dropdown("Demo", [NONE])
            self.g_traj = gui.add_dropdown("Trajectory", [NONE])
            self.g_warp = gui.add_dropdown("Warp", [NONE])
            self.g_reload = gui.add_button("Reload lists")
        with gui.add_folder("Frames"):
            self.g_frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
            self.g_prev = gui.add_button("◀ Previous")
            self.g_next = gui.add_button("Next ▶")
            self.g_bad = gui.add_button("Mark frame bad / good", color="red")
            self.g_status = gui.add_markdown("No demonstration selected.")
        with gui.add_folder("Trajectory"):
            self.g_step = gui.add_slider("Step", min=0, max=1, step=1, initial_value=0)
            self.g_frames_vis = gui.add_checkbox("Object frames", True)
            self.g_hand_vis = gui.add_checkbox("Hand", True)
            self.g_info = gui.add_markdown("")
        with gui.add_folder("Robot"):
            self.g_time = gui.add_slider("Plan time", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.g_robot_info = gui.add_markdown("Select a warp with a run to see the Panda.")

        def guarded(fn: Callable[[], None]) -> Callable[[Any], None]:
            def cb(_: Any) -> None:
                if self._quiet:
                    return
                try:
                    fn()
                except Exception:  # a GUI callback must never kill the viewer thread
                    log.exception("viewer callback failed")

            return cb

        self.g_demo.on_update(guarded(lambda: self.show_demo(_id(self.g_demo.value), None)))
        self.g_traj.on_update(guarded(lambda: self.show_demo(self.sel.demo_id, _id(self.g_traj.value))))
        self.g_warp.on_update(guarded(self._on_warp))
        self.g_reload.on_click(guarded(self.reload_lists))
        self.g_frame.on_update(guarded(lambda: self.set_frame(int(self.g_frame.value))))
        self.g_prev.on_click(guarded(lambda: self.set_frame(self.sel.frame - 1)))
        self.g_next.on_click(guarded(lambda: self.set_frame(self.sel.frame + 1)))
        self.g_bad.on_click(guarded(lambda: (self.toggle_bad(), None)[1]))
        self.g_step.on_update(guarded(lambda: self.set_step(int(self.g_step.value))))
        self.g_frames_vis.on_update(guarded(self._apply_visibility))
        self.g_hand_vis.on_update(guarded(self._apply_visibility))
        self.g_time.on_update(guarded(lambda: self._show_robot_at(int(self.g_time.value))))

    def _set_quiet(self, handle: Any, attr: str, value: Any) -> None:
        self._quiet = True
        try:
            setattr(handle, attr, value)
        finally:
            self._quiet = False

    def _set_options(self, dd: Any, options: list[str], value: str) -> None:
        self._quiet = True
        try:
            dd.options = options or [NONE]
            dd.value = value if value in (options or [NONE]) else (options or [NONE])[0]
        finally:
            self._quiet = False

    def _slider(self, s: Any, n: int, value: int) -> None:
        self._quiet = True
        try:
            s.max = max(1, n - 1)
            s.value = min(max(0, value), max(0, n - 1))
            s.disabled = n <= 1
        finally:
            self._quiet = False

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
        current = next((o for o in options if _id(o) == self.sel.demo_id), options[-1] if options else NONE)
        self._set_options(self.g_demo, options, current)
        if self.sel.demo_id is not None:
            self.show_demo(self.sel.demo_id, self.sel.trajectory_id)

    def _on_warp(self) -> None:
        wid = _id(self.g_warp.value)
        if wid is None:
            self.show_demo(self.sel.demo_id, self.sel.trajectory_id)
        else:
            self.show_warp(wid)

    # ---------------------------------------------------------------- demo ---------------------
    def show_demo(self, demo_id: int | None, trajectory_id: int | None) -> None:
        with self.lock:
            self.scene_nodes.clear("/warp")
            self.scene_nodes.clear("/live")
            self.scene_nodes.clear("/robot")
            self.scene_nodes.clear("/grasps")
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
            if demo_id != self.sel.demo_id:
                trajectory_id = trajectory_id if trajectory_id is not None else None
            self.sel.demo_id = demo_id
            topts = self.data.trajectory_options(demo_id)
            if trajectory_id is None and topts and self.sel.trajectory_id is None:
                trajectory_id = _id(topts[-1])
            if trajectory_id is not None and trajectory_id not in [_id(o) for o in topts]:
                trajectory_id = _id(topts[-1]) if topts else None
            self.sel.trajectory_id = trajectory_id
            self._set_options(self.g_traj, topts, next((o for o in topts if _id(o) == trajectory_id), NONE))
            self._set_options(self.g_warp, [NONE, *self.data.warp_options(trajectory_id)], NONE)
            self._load_trajectory(trajectory_id)
            start = int(self._traj_doc["start_frame"]) if self._traj_doc else 0
            self._slider(self.g_frame, self._num_frames, start)
            self.g_info.content = self._traj_summary(name)
            self.set_frame(start)
            self._show_trajectory_nodes()

    def _load_trajectory(self, trajectory_id: int | None) -> None:
        self.scene_nodes.clear("/traj")
        self._traj_doc = None
        self._object_points = None
        if trajectory_id is None:
            self._slider(self.g_step, 1, 0)
            return
        doc = self.data.trajectory_document(trajectory_id)
        if doc is None or poses(doc.get("T_cam_object")) is None:
            return
        self._traj_doc = doc
        frames = list(doc["frames"])
        self._slider(self.g_step, len(frames), 0)
        self.sel.step = 0
        # Object points at the first sampled frame (object mask, lifted), demo camera frame.
        try:
            self._object_points = self.data.object_points(self.sel.demo_id or 0, int(frames[0]))
        except (LookupError, KeyError, ValueError) as exc:
            log.warning("viewer: no object points for trajectory %s: %s", trajectory_id, exc)

    def _traj_summary(self, name: str) -> str:
        d = self._traj_doc
        if d is None:
            return f"**{name}**: no trajectory extracted yet."
        steps = d.get("steps") or []
        weak = [i for i, st in enumerate(steps) if st.get("weak")]
        rmse = [float(st.get("rmse", 0.0)) * 1000 for st in steps]
        return (
            f"**{name}** · trajectory `{self.sel.trajectory_id}` ({d.get('method', '')}): "
            f"{len(d['frames'])} sampled frames, mean RMSE {np.mean(rmse) if rmse else 0:.2f} mm"
            + (f", weak steps {weak}" if weak else "")
        )

    def _show_trajectory_nodes(self) -> None:
        d = self._traj_doc
        if d is None:
            return
        T = poses(d["T_cam_object"])
        assert T is not None
        scene = self.server.scene
        wxyz = np.stack([wxyz_pos(t)[0] for t in T])
        pos = T[:, :3, 3]
        self.scene_nodes.add(
            "/traj/frames",
            lambda: scene.add_batched_axes("/traj/frames", wxyz, pos, axes_length=0.03, axes_radius=0.0015),
        )
        if len(pos) >= 2:
            self.scene_nodes.add(
                "/traj/path",
                lambda: scene.add_spline_catmull_rom(
                    "/traj/path", pos, color=COLORS["trajectory"], thickness=3.0, thickness_units="screen"
                ),
            )
        hand = d.get("hand_in_object")
        if hand is not None:
            h = np.append(np.asarray(hand, dtype=np.float64), 1.0)
            hp = (T @ h)[:, :3]
            if len(hp) >= 2:
                self.scene_nodes.add(
                    "/traj/hand_path",
                    lambda: scene.add_spline_catmull_rom(
                        "/traj/hand_path", hp, color=COLORS["hand"], thickness=2.0, thickness_units="screen"
                    ),
                )
        self.set_step(self.sel.step)

    def set_step(self, step: int) -> None:
        with self.lock:
            if self.sel.warp_id is not None:
                self._show_warp_step(step)
                return
            d = self._traj_doc
            if d is None:
                return
            T = poses(d["T_cam_object"])
            assert T is not None
            step = int(np.clip(step, 0, len(T) - 1))
            self.sel.step = step
            self._set_quiet(self.g_step, "value", step)
            scene = self.server.scene
            q, p = wxyz_pos(T[step])
            self.scene_nodes.add(
                "/traj/current",
                lambda: scene.add_frame("/traj/current", axes_length=0.06, axes_radius=0.003, wxyz=q, position=p),
            )
            if self._object_points is not None:
                M = T[step] @ np.linalg.inv(T[0])
                moved = self._object_points @ M[:3, :3].T + M[:3, 3]
                moved, cols = subsample(moved, np.tile(np.asarray(COLORS["object"], np.uint8), (len(moved), 1)), 8000)
                self.scene_nodes.add(
                    "/traj/object_points",
                    lambda: scene.add_point_cloud("/traj/object_points", moved, cols, point_size=0.004),
                )
            hand = d.get("hand_in_object")
            if hand is not None:
                hp = (T[step] @ np.append(np.asarray(hand, dtype=np.float64), 1.0))[:3]
                self.scene_nodes.add(
                    "/traj/hand",
                    lambda: scene.add_icosphere("/traj/hand", radius=0.012, color=COLORS["hand"], position=hp),
                )
            frame = int(d["frames"][step])
            if frame != self.sel.frame:
                self.set_frame(frame)
            self._apply_visibility()

    def _apply_visibility(self) -> None:
        for name, h in self.nodes.items():
            if name in ("/traj/frames", "/traj/current", "/warp/frames"):
                h.visible = bool(self.g_frames_vis.value)
            if name.endswith("/hand") or name.endswith("/hand_path"):
                h.visible = bool(self.g_hand_vis.value)

    def set_frame(self, index: int) -> None:
        with self.lock:
            if self.sel.demo_id is None or self._num_frames == 0:
                return
            index = int(np.clip(index, 0, self._num_frames - 1))
            self.sel.frame = index
            self._set_quiet(self.g_frame, "value", index)
            if self.sel.warp_id is not None:
                self._update_status()
                return
            cloud = self.data.frame_cloud(self.sel.demo_id, index)
            pts, cols = subsample(cloud.points, cloud.colors)
            self._aim_camera(pts)
            self.scene_nodes.add(
                "/demo/cloud",
                lambda: self.server.scene.add_point_cloud("/demo/cloud", pts, cols, point_size=0.003),
            )
            self._update_status()

    def _aim_camera(self, points: np.ndarray, *, force: bool = False) -> None:
        """Look at the cloud from just behind the recording camera (OpenCV: +z forward, -y up)."""
        if len(points) == 0 or (self._aimed and not force):
            return
        self._aimed = True
        target = np.median(points, axis=0)
        eye = np.array([0.0, -0.15, -0.25])
        # Browsers that connect from now on start there (a connected client's camera is its own).
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = eye, target, (0.0, -1.0, 0.0)

    def _update_status(self) -> None:
        if self.sel.demo_id is None:
            return self._set_status("No demonstration selected.")
        bad = self.data.frame_bad(self.sel.demo_id, self.sel.frame)
        sampled = self._traj_doc is not None and self.sel.frame in self._traj_doc["frames"]
        self._set_status(
            f"Frame **{self.sel.frame}** / {self._num_frames - 1}: "
            + ("**bad** (excluded)" if bad else "good")
            + (" · sampled" if sampled else "")
        )

    def _set_status(self, text: str) -> None:
        self.g_status.content = text

    def toggle_bad(self) -> bool:
        with self.lock:
            if self.sel.demo_id is None:
                raise LookupError("no demonstration selected")
            value = self.data.toggle_bad(self.sel.demo_id, self.sel.frame)
            self._update_status()
            return value

    # ---------------------------------------------------------------- warp ---------------------
    def show_warp(self, warp_id: int) -> None:
        with self.lock:
            ws = self.data.warp_scene(warp_id)
            if ws is None:
                self._set_status(f"Warp {warp_id} no longer exists.")
                return
            doc, run_doc = ws.doc, ws.run_doc
            self.sel.warp_id = warp_id
            self._sync_warp_dropdown(ws)
            for prefix in ("/demo", "/traj", "/live", "/warp", "/grasps", "/robot"):
                self.scene_nodes.clear(prefix)
            scene = self.server.scene
            if ws.live_points is not None and ws.live_colors is not None:
                pts, cols = subsample(ws.live_points, ws.live_colors)
                self._aim_camera(pts, force=True)
                self.scene_nodes.add(
                    "/live/cloud", lambda: scene.add_point_cloud("/live/cloud", pts, cols, point_size=0.003)
                )
            self._warp_doc = doc
            paths = {
                "blended": poses(doc.get("T_cam_object")),
                "object_anchored": poses(doc.get("T_cam_object_object_anchored")),
                "secondary_anchored": poses(doc.get("T_cam_object_secondary_anchored")),
            }
            for key, T in paths.items():
                if T is None or len(T) < 2:
                    continue
                self.scene_nodes.add_path(f"/warp/{key}", T[:, :3, 3], COLORS[key])
            Tb = paths["blended"]
            if Tb is not None:
                wxyz = np.stack([wxyz_pos(t)[0] for t in Tb])
                self.scene_nodes.add(
                    "/warp/frames",
                    lambda: scene.add_batched_axes(
                        "/warp/frames", wxyz, Tb[:, :3, 3], axes_length=0.03, axes_radius=0.0015
                    ),
                )
                self._slider(self.g_step, len(Tb), 0)
            hand = doc.get("hand_cam")
            if hand is not None:
                self.scene_nodes.add(
                    "/warp/hand",
                    lambda: scene.add_icosphere(
                        "/warp/hand", radius=0.012, color=COLORS["hand"], position=np.asarray(hand, dtype=np.float64)
                    ),
                )
            T_cam_base = self.robot.simulated_base(ws.sim_key)
            self.robot.show_grasps(run_doc, T_cam_base)
            self._setup_robot(run_doc, T_cam_base)
            om = doc.get("object_match") or {}
            self.g_info.content = (
                f"Warp `{warp_id}` onto live scene `{ws.live_name or '?'}`: "
                f"{len(doc.get('frames', []))} poses, mixing {doc.get('mixing', '?')}, "
                f"object match {om.get('inliers', '?')} inliers · paths: blended (green), "
                f"object-anchored (blue), secondary-anchored (amber)"
            )
            self._show_warp_step(0)

    def _sync_warp_dropdown(self, warp: WarpScene) -> None:
        """Show ``warp`` as selected in the dropdowns (also when chosen from code, not the GUI)."""
        demo_id = warp.demo_id
        if demo_id is not None and demo_id != self.sel.demo_id:
            self.sel.demo_id = demo_id
            self._set_options(
                self.g_demo,
                list(self.g_demo.options),
                next((o for o in self.g_demo.options if _id(o) == demo_id), self.g_demo.value),
            )
        self.sel.trajectory_id = warp.trajectory_id
        topts = self.data.trajectory_options(demo_id) if demo_id is not None else []
        self._set_options(self.g_traj, topts, next((o for o in topts if _id(o) == warp.trajectory_id), NONE))
        wopts = [NONE, *self.data.warp_options(warp.trajectory_id)]
        self._set_options(self.g_warp, wopts, next((o for o in wopts if _id(o) == warp.warp_id), NONE))

    def _show_warp_step(self, step: int) -> None:
        Tb = poses(self._warp_doc.get("T_cam_object"))
        if Tb is None:
            return
        step = int(np.clip(step, 0, len(Tb) - 1))
        self.sel.step = step
        self._set_quiet(self.g_step, "value", step)
        q, p = wxyz_pos(Tb[step])
        self.scene_nodes.add(
            "/warp/current",
            lambda: self.server.scene.add_frame(
                "/warp/current", axes_length=0.06, axes_radius=0.003, wxyz=q, position=p
            ),
        )
        self._apply_visibility()

    def _setup_robot(self, run_doc: dict[str, Any], T_cam_base: np.ndarray | None) -> None:
        self.g_robot_info.content = self.robot.load(run_doc, T_cam_base)
        self._slider(self.g_time, max(1, self.robot.num_samples), 0)
        self._show_robot_at(0)

    def _show_robot_at(self, k: int) -> None:
        text = self.robot.show_at(k)
        if text is not None:
            self.g_robot_info.content = text


def _id(option: str | None) -> int | None:
    """'12: name' -> 12; '(none)' -> None."""
    if not option or option == NONE:
        return None
    head = str(option).split(":", 1)[0]
    return int(head) if head.isdigit() else None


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
        handle._viewer = _Viewer(server, db, blobs, nodes)
    except Exception:
        server.stop()
        raise
    return handle
