"""The frames an extraction reads, decoded ahead of their use in one background thread.

Decoding a 640x480 PNG colour frame takes ~13 ms of the extraction's ~1.5 s (11 sampled frames plus the
re-tracking's intermediate ones); the decoder (OpenCV, numpy's file reads) releases the GIL, so on a machine
with a second core the next sampled frames are decoded while the current step is tracked. The frames and their
order are the same as when read on demand: only when the decoding happens changes.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from types import TracebackType

import numpy as np

from ditto_core.recording import Recording

__all__ = ["FrameLoader"]

Frame = tuple[np.ndarray, np.ndarray]  # (H, W, 3) uint8 RGB, (H, W) float32 depth in metres


class FrameLoader:
    """``(rgb, depth)`` of a recording's frames: the last ``keep`` kept, and after each request the next
    ``ahead`` frames of ``order`` (the sampled frames) decoded in a background thread (0: none, all on demand).

    ``wait_s`` counts the seconds the caller spent in :meth:`get` (decoding on demand or waiting for a frame
    decoded ahead). Use as a context manager (or call :meth:`close`) to stop the thread."""

    def __init__(self, recording: Recording, order: Sequence[int] = (), *, ahead: int = 2, keep: int = 8) -> None:
        self._recording = recording
        self._next = {int(f): [int(g) for g in order[k + 1 : k + 1 + ahead]] for k, f in enumerate(order)}
        self._keep = max(1, keep)
        self._done: OrderedDict[int, Frame] = OrderedDict()
        self._pending: dict[int, Future[Frame]] = {}
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="ditto-frames") if ahead > 0 and order else None
        self.wait_s = 0.0

    def _read(self, i: int) -> Frame:
        return self._recording.rgb(i), self._recording.depth(i)

    def get(self, i: int) -> Frame:
        """The frame ``i`` (its arrays are shared with later calls: do not modify them)."""
        t = time.perf_counter()
        if i in self._done:
            self._done.move_to_end(i)
            out = self._done[i]
        else:
            future = self._pending.pop(i, None)
            out = future.result() if future is not None else self._read(i)
            self._done[i] = out
            while len(self._done) > self._keep:
                self._done.popitem(last=False)
        if self._pool is not None:
            for j in self._next.get(i, ()):
                if j not in self._done and j not in self._pending:
                    self._pending[j] = self._pool.submit(self._read, j)
        self.wait_s += time.perf_counter() - t
        return out

    def close(self) -> None:
        """Stop the background thread (frames still queued are not decoded)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._pending.clear()

    def __enter__(self) -> FrameLoader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
