"""The CPU shortcuts of the segmentation give the values of the computations they replace."""

from __future__ import annotations

import numpy as np
import pytest

from ditto_core.recording import Recording, TimeSteps
from ditto_core.segment.pipeline import _with_frame_cache
from ditto_core.segment.propagate import ColorModel, depth_squared, freeze_depth


def test_depth_squared_is_nan_to_num_squared_on_valid_depth() -> None:
    rng = np.random.default_rng(0)
    d = rng.uniform(0.2, 3.0, (30, 40)).astype(np.float32)
    d[rng.random(d.shape) < 0.2] = np.nan
    d[0, :5] = [0.0, np.inf, -np.inf, -1.0, 0.5]
    got = depth_squared(d)
    ok = np.isfinite(d) & (d > 0)
    assert got.dtype == np.float32 and (got[ok] == (np.nan_to_num(d) ** 2)[ok]).all()
    assert (got[~np.isfinite(d)] == 0).all()
    assert not got.flags.writeable
    # a writeable array is squared on every call: written in place, its square follows (an identity cache did not)
    d[1, 1] = 2.0
    assert float(depth_squared(d)[1, 1]) == 4.0


def test_frozen_depth_squares_once_per_array() -> None:
    d = np.full((6, 8), 1.5, np.float32)
    f = freeze_depth(d)
    assert f is d and not d.flags.writeable  # owns its data: frozen in place
    got = depth_squared(f)
    assert depth_squared(f) is got and float(got[0, 0]) == 2.25  # one frame's tests share the squared image
    e = freeze_depth(np.full((6, 8), 1.5, np.float32))
    assert depth_squared(e) is not got  # another array, even with equal values, gets its own
    with pytest.raises(ValueError):
        f[0, 0] = 3.0  # a frozen image cannot change under its cached square
    stack = np.ones((2, 6, 8), np.float32)
    v = freeze_depth(stack[1])  # a view (a recording's in-memory stack): frozen as a copy, the stack untouched
    assert v.flags.owndata and stack.flags.writeable and depth_squared(v) is depth_squared(v)


def test_depth_squared_cache_is_per_thread() -> None:
    import threading

    f = freeze_depth(np.full((4, 4), 2.0, np.float32))
    mine = depth_squared(f)
    got: list[np.ndarray] = []
    th = threading.Thread(target=lambda: got.append(depth_squared(f)))
    th.start()
    th.join()
    assert got[0] is not mine and (got[0] == mine).all()


def test_color_model_table_follows_added_colours() -> None:
    m = ColorModel()
    red = np.zeros((40, 40, 3), np.uint8)
    red[..., 0] = 200
    blue = np.zeros((40, 40, 3), np.uint8)
    blue[..., 2] = 200
    ones = np.ones((40, 40), bool)
    m.add(red, ones)
    i_red, i_blue = ColorModel.index(red[:1, :1])[0, 0], ColorModel.index(blue[:1, :1])[0, 0]
    before = m.likelihood(np.array([i_red, i_blue]))
    assert before[0] > 10 * before[1]
    m.add(blue, ones, weight=3.0)  # the cached table must be recomputed
    after = m.likelihood(np.array([i_red, i_blue]))
    assert after[1] > 2 * after[0]
    fresh = ColorModel()
    fresh.counts = m.counts.copy()
    assert np.allclose(after, fresh.likelihood(np.array([i_red, i_blue])))


def test_depth_cache_serves_cached_frames_and_loads_the_rest() -> None:
    loads: list[int] = []

    def load_depth(i: int) -> np.ndarray:
        loads.append(i)
        return np.full((2, 3), float(i), np.float32)

    from ditto_core.camera import Intrinsics

    rec = Recording(
        intrinsics=Intrinsics(10.0, 10.0, 1.0, 1.0, 3, 2), num_frames=3, time_steps=TimeSteps(),
        load_rgb=lambda i: np.zeros((2, 3, 3), np.uint8), load_depth=load_depth,
        load_mask=lambda k, i: None, source="<test>", layout="arrays",
    )  # fmt: skip
    cached = np.full((2, 3), 7.0, np.float32)
    rc = _with_frame_cache(rec, {1: cached})
    assert rc.depth(1) is cached and loads == []
    assert float(rc.depth(2)[0, 0]) == 2.0 and loads == [2]
    assert _with_frame_cache(rec, {}) is rec
    # cached RGB frames are served the same way; the others are loaded
    rgb1 = np.full((2, 3, 3), 9, np.uint8)
    rr = _with_frame_cache(rec, {}, {1: rgb1})
    assert rr.rgb(1) is rgb1 and int(rr.rgb(2).max()) == 0


def test_depth_valid_is_valid_depth_and_shared_for_frozen_images() -> None:
    from ditto_core.camera import valid_depth
    from ditto_core.segment.propagate import depth_valid

    d = np.array([[0.5, np.nan, 0.0], [np.inf, -1.0, 2.0]], np.float32)
    assert (depth_valid(d) == valid_depth(d)).all() and not depth_valid(d).flags.writeable
    d[0, 0] = np.nan  # writeable: computed on every call, so it follows the write
    assert not depth_valid(d)[0, 0]
    f = freeze_depth(d)
    assert depth_valid(f) is depth_valid(f) and (depth_valid(f) == valid_depth(d)).all()
    assert depth_valid(f) is not depth_squared(f)  # one cache entry per kind
