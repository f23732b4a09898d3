"""Timing a joint path: a C2 cubic spline whose velocities and accelerations stay within the Panda's limits.

:func:`time_parameterize` times a (K, 7) joint path (radians) rest to rest; :func:`concat` joins two timed
paths end to start. Times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ditto_core.errors import IKFailed

__all__ = ["TimedPath", "concat", "time_parameterize"]


@dataclass(frozen=True)
class TimedPath:
    """A joint trajectory: knots ``times`` (K,) seconds, ``q`` (K, 7) radians; ``spline`` interpolates C2."""

    times: np.ndarray
    q: np.ndarray
    spline: CubicSpline

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float | np.ndarray) -> np.ndarray:
        """Joint angles (7,) or (n, 7) at time(s) ``t``, clamped to [0, duration]."""
        return np.asarray(self.spline(np.clip(t, 0.0, self.duration)))

    def velocity(self, t: float | np.ndarray) -> np.ndarray:
        return np.asarray(self.spline(np.clip(t, 0.0, self.duration), 1))

    def acceleration(self, t: float | np.ndarray) -> np.ndarray:
        return np.asarray(self.spline(np.clip(t, 0.0, self.duration), 2))


def time_parameterize(
    q: np.ndarray,
    *,
    v_max: np.ndarray,
    a_max: np.ndarray,
    speed: float = 0.5,
    min_duration: float = 0.2,
    samples_per_segment: int = 8,
) -> TimedPath:
    """Time a joint path (K, 7) so that |dq/dt| <= ``speed`` * v_max and |d2q/dt2| <= ``speed`` * a_max.

    Segment durations start from the velocity bound of each segment, then the whole clamped spline
    (zero velocity at both ends) is stretched until the sampled velocity and acceleration bounds hold.
    Raises :class:`IKFailed` for a path with non-finite entries.
    """
    q = np.asarray(q, dtype=np.float64).reshape(-1, 7)
    if not np.all(np.isfinite(q)):
        raise IKFailed("the joint path contains non-finite values")
    vl = np.asarray(v_max) * speed
    al = np.asarray(a_max) * speed
    if len(q) == 1:
        q = np.vstack([q, q])
    dq = np.abs(np.diff(q, axis=0))
    seg = np.maximum((dq / vl).max(axis=1), 1e-3)
    # short moves are limited by acceleration: t >= 2 sqrt(d / a) for a rest-to-rest move
    seg = np.maximum(seg, 2.0 * np.sqrt((dq / al).max(axis=1)) / np.sqrt(len(seg)))
    total = float(seg.sum())
    if total < min_duration:
        seg *= min_duration / total
    for _ in range(12):
        times = np.concatenate([[0.0], np.cumsum(seg)])
        sp = CubicSpline(times, q, bc_type="clamped")
        ts = np.linspace(0.0, times[-1], max(len(times) * samples_per_segment, 50))
        vr = float((np.abs(sp(ts, 1)) / vl).max())
        ar = float((np.abs(sp(ts, 2)) / al).max())
        scale = max(vr, np.sqrt(ar))
        if scale <= 1.0:
            break
        seg *= scale * 1.02
    times = np.concatenate([[0.0], np.cumsum(seg)])
    return TimedPath(times, q, CubicSpline(times, q, bc_type="clamped"))


def concat(a: TimedPath, b: TimedPath) -> TimedPath:
    """``a`` then ``b`` (``b`` starts where ``a`` ends, at rest): one path, each part keeping its spline."""
    times = np.concatenate([a.times, a.times[-1] + b.times[1:]])
    q = np.vstack([a.q, b.q[1:]])
    # keep each part's own spline: a piecewise evaluation through a wrapper spline of the knots would
    # overshoot at the junction (rest-to-rest there)
    return TimedPath(times, q, _Piecewise(a, b))  # type: ignore[arg-type]


class _Piecewise:
    """Callable like a CubicSpline (``f(t, nu=0)``) that evaluates ``a`` then ``b``."""

    def __init__(self, a: TimedPath, b: TimedPath) -> None:
        self.a, self.b, self.t_split = a, b, a.duration

    def __call__(self, t: float | np.ndarray, nu: int = 0) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        scalar = t.ndim == 0
        tt = np.atleast_1d(t)
        out = np.empty((len(tt), 7))
        first = tt <= self.t_split
        if first.any():
            out[first] = self.a.spline(tt[first], nu)
        if (~first).any():
            out[~first] = self.b.spline(np.clip(tt[~first] - self.t_split, 0.0, self.b.duration), nu)
        return out[0] if scalar else out
