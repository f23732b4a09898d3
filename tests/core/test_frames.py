"""ditto_core.frames.FrameLoader: the same frames as on-demand reads, each decoded once, the next sampled ones in a
background thread, and errors raised where the frame is asked for."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from ditto_core.camera import Intrinsics
from ditto_core.errors import InvalidRecording
from ditto_core.frames import FrameLoader
from ditto_core.recording import Recording


def _recording(n: int = 12) -> tuple[Recording, list[tuple[int, str]]]:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (n, 6, 8, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 1.0, (n, 6, 8)).astype(np.float32)
    rec = Recording.from_arrays(rgb, depth, Intrinsics(fx=10, fy=10, cx=4, cy=3, width=8, height=6))
    reads: list[tuple[int, str]] = []
    load = rec.load_rgb

    def counted(i: int) -> np.ndarray:
        reads.append((i, threading.current_thread().name))
        if i == 11:
            raise InvalidRecording("frame 11 is unreadable")
        return load(i)

    return dataclasses.replace(rec, load_rgb=counted), reads


def test_frames_match_on_demand_reads_and_are_decoded_once_ahead() -> None:
    rec, reads = _recording()
    order = [0, 2, 4, 6, 8]
    with FrameLoader(rec, order, ahead=2, keep=8) as frames:
        for i in order + [3, 4]:  # an intermediate frame (re-tracking) and a repeated one
            rgb, depth = frames.get(i)
            assert np.array_equal(rgb, rec.rgb(i) if i != 11 else rgb) and np.array_equal(depth, rec.depth(i))
        assert frames.wait_s >= 0.0
    own = [(i, t) for i, t in reads if t == threading.current_thread().name]
    loaded = [(i, t) for i, t in reads if t != threading.current_thread().name]
    # the comparisons above read rec.rgb(i) in this thread too: the loader's own reads are the others
    assert sorted(i for i, _ in loaded) == [2, 4, 6, 8] and all(t.startswith("ditto-frames") for _, t in loaded)
    assert sorted(i for i, _ in own) == sorted([0, 0, 2, 4, 6, 8, 3, 3, 4])  # frame 0 and 3 on demand, once each


def test_no_thread_without_order_and_errors_surface_at_get() -> None:
    rec, reads = _recording()
    with FrameLoader(rec, ahead=0) as frames:
        frames.get(1)
        frames.get(1)
    assert reads == [(1, threading.current_thread().name)]
    with FrameLoader(rec, [10, 11], ahead=1) as frames:
        frames.get(10)  # 11 is decoded ahead (and fails there)
        with pytest.raises(InvalidRecording, match="unreadable"):
            frames.get(11)


def test_least_recently_used_frames_are_dropped() -> None:
    rec, reads = _recording()
    with FrameLoader(rec, ahead=0, keep=2) as frames:
        for i in (1, 2, 1, 3, 1, 2):
            frames.get(i)
    assert [i for i, _ in reads] == [1, 2, 3, 2]
