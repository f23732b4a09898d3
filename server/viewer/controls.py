"""The viewer's GUI controls: the widgets of its side panel and the setters the code uses on them.

The viewer wires the callbacks (:mod:`server.viewer.app`); values the code itself sets go through
:meth:`Controls.set_quietly`, :meth:`Controls.set_options` and :meth:`Controls.slider`, which mute the
callbacks meanwhile, so only what a user does in the browser triggers one.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from server.viewer.scene import NONE

__all__ = ["Controls", "option_id"]

log = logging.getLogger(__name__)


def option_id(option: str | None) -> int | None:
    """'12: name' -> 12; '(none)' -> None."""
    if not option or option == NONE:
        return None
    head = str(option).split(":", 1)[0]
    return int(head) if head.isdigit() else None


class Controls:
    """The panel: Data (demo, trajectory, warp dropdowns), Frames, Trajectory and Robot folders."""

    def __init__(self, gui: Any) -> None:
        self.quiet = False  # set while the code itself changes GUI values
        with gui.add_folder("Data"):
            self.demo = gui.add_dropdown("Demo", [NONE])
            self.trajectory = gui.add_dropdown("Trajectory", [NONE])
            self.warp = gui.add_dropdown("Warp", [NONE])
            self.reload = gui.add_button("Reload lists")
        with gui.add_folder("Frames"):
            self.frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
            self.prev = gui.add_button("◀ Previous")
            self.next = gui.add_button("Next ▶")
            self.bad = gui.add_button("Mark frame bad / good", color="red")
            self.status = gui.add_markdown("No demonstration selected.")
        with gui.add_folder("Trajectory"):
            self.step = gui.add_slider("Step", min=0, max=1, step=1, initial_value=0)
            self.frames_visible = gui.add_checkbox("Object frames", True)
            self.hand_visible = gui.add_checkbox("Hand", True)
            self.info = gui.add_markdown("")
        with gui.add_folder("Robot"):
            self.plan_time = gui.add_slider("Plan time", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.robot_info = gui.add_markdown("Select a warp with a run to see the Panda.")

    def guarded(self, fn: Callable[[], None]) -> Callable[[Any], None]:
        """A GUI callback running ``fn``: skipped while the code sets values, never raising."""

        def cb(_: Any) -> None:
            if self.quiet:
                return
            try:
                fn()
            except Exception:  # a GUI callback must never kill the viewer thread
                log.exception("viewer callback failed")

        return cb

    def set_quietly(self, handle: Any, attr: str, value: Any) -> None:
        self.quiet = True
        try:
            setattr(handle, attr, value)
        finally:
            self.quiet = False

    def set_options(self, dd: Any, options: list[str], value: str) -> None:
        """Give dropdown ``dd`` these options ((none) when empty) and select ``value`` (else the first)."""
        self.quiet = True
        try:
            dd.options = options or [NONE]
            dd.value = value if value in (options or [NONE]) else (options or [NONE])[0]
        finally:
            self.quiet = False

    def slider(self, s: Any, n: int, value: int) -> None:
        """Make slider ``s`` span ``n`` positions (disabled when fewer than 2) and set it to ``value``."""
        self.quiet = True
        try:
            s.max = max(1, n - 1)
            s.value = min(max(0, value), max(0, n - 1))
            s.disabled = n <= 1
        finally:
            self.quiet = False
