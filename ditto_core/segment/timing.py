"""Grasp and release frames from hand-object distance and object motion (``time_steps.yaml``).

Semantics of the DITTO dataset's ``time_steps.yaml``: ``t_start`` is the frame where the hand is in
contact with the manipulated object (the trajectory starts there), ``t_stop`` the frame of release.
Here ``t_start`` is the frame where the hand stops moving relative to the object before its motion
onset (it has closed on it), and ``t_stop`` the last frame before the hand moves relative to the
object again (it lets go); without that flow cue, the hand-contact run leading into the motion onset
and the first frame after the motion where the hand has left. User overrides win over both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ditto_core.recording import TimeSteps

__all__ = ["TimingConfig", "TimingEstimate", "estimate_time_steps"]


@dataclass(frozen=True)
class TimingConfig:
    """Options of the grasp/release estimate."""

    contact_distance: float = 0.02  # m, hand-object 3D distance counted as contact
    release_distance: float = 0.03  # m, the hand has left the object beyond this
    motion_threshold: float = 0.006  # m, displacement from the first frame that counts as moved
    speed_threshold: float = 0.0015  # m per frame: slower counts as resting
    rest_frames: int = 3  # the object rests once it is this many frames below the speed threshold
    max_lead: int = 6  # frames: contact may start at most this long before the motion onset
    hand_flow: float = 1.0  # px per frame of hand motion relative to the object that means "not holding"
    arrived_fraction: float = 0.75  # a release happens once the object moved this much of its largest displacement
    t_start_override: int | None = None  # user's t_start (wins)
    t_stop_override: int | None = None  # user's t_stop (wins)


@dataclass(frozen=True)
class TimingEstimate:
    """Result of :func:`estimate_time_steps`: the time steps plus the cues they came from."""

    time_steps: TimeSteps
    motion_onset: int | None
    motion_end: int | None
    source: dict[str, str]  # {"t_start": "auto"|"user"|"none", "t_stop": ...}


def _run_start(flags: np.ndarray, end: int) -> int | None:
    """Start of the run of True flags that ends at ``end`` (inclusive), or None if flags[end] is False."""
    if end < 0 or not flags[end]:
        return None
    i = end
    while i > 0 and flags[i - 1]:
        i -= 1
    return i


def _starting(v: np.ndarray, j: int, onset: int, speed_threshold: float) -> bool:
    """The object moves at frame ``j`` (speed ``v[j]`` >= ``speed_threshold``), or is speeding up into the
    motion onset from there (``v[j]`` >= half of it and ``v`` never slower on the way to ``onset``)."""
    if v[j] >= speed_threshold:
        return True
    return bool(v[j] >= 0.5 * speed_threshold and np.all(np.diff(v[j : onset + 1]) >= 0.0))


def estimate_time_steps(
    hand_distance: np.ndarray,
    displacement: np.ndarray,
    config: TimingConfig | None = None,
    *,
    hand_motion: np.ndarray | None = None,
    speed: np.ndarray | None = None,
    carried: np.ndarray | None = None,
) -> TimingEstimate:
    """Estimate ``t_start``/``t_stop``.

    ``hand_motion`` (px per frame, the hand's flow that the object's rigid motion does not explain)
    is near zero while the hand holds the object and jumps when the hand arrives or lets go; where
    it is given it refines both frames.

    Args:
        hand_distance: (N,) metres, minimal 3D distance between hand and object points per frame;
            NaN where no hand is visible.
        displacement: (N,) metres, how far the object has moved from its first-frame pose (the
            largest displacement of its model points).
        config: thresholds and user overrides.
        hand_motion: (N,) px, optional, NaN where unknown; entry t is the motion from frame t-1 to t.
        speed: (N,) metres, optional, the object's motion from frame t-1 to t (else from ``displacement``).
        carried: (N,) bool, optional: the step into frame t was fitted on the holding hand's pixels (the
            object hidden in the hand). Such a step cannot see the hand move relative to the object, so
            a carried object that rests where it arrived and then moves again is the hand leaving it.

    Returns:
        A :class:`TimingEstimate`; ``t_start``/``t_stop`` are None when the object never moves.
    """
    cfg = config or TimingConfig()
    d = np.asarray(hand_distance, dtype=np.float64)
    x = np.asarray(displacement, dtype=np.float64)
    n = x.shape[0]
    contact = np.nan_to_num(d, nan=np.inf) < cfg.contact_distance
    moved = np.nan_to_num(x) > cfg.motion_threshold
    onset: int | None = None
    xs = np.nan_to_num(x)
    for i in range(n):  # first frame from which the object stays moved and keeps moving away (not grasp jitter)
        ahead = xs[min(i + cfg.rest_frames + 2, n - 1)]
        if moved[i] and (i + 1 >= n or moved[i + 1]) and (ahead > 2 * xs[i] or i + 1 >= n):
            onset = i
            break
    t_start: int | None = None
    t_stop: int | None = None
    end: int | None = None
    if onset is not None:
        # the grasp: contact run that leads into the onset (the frame before motion is the last static one)
        prev = max(onset - 1, 0)
        lead = next((j for j in range(prev, max(prev - cfg.max_lead, -1), -1) if contact[j]), None)
        if lead is not None:
            s = _run_start(contact, lead)
            t_start = max(s if s is not None else lead, onset - cfg.max_lead)
        else:
            t_start = prev
        # the end of motion: speed stays below threshold for rest_frames (after the peak displacement)
        # unknown speed (a lost step) is not rest
        v = np.abs(np.diff(np.nan_to_num(x), prepend=x[0])) if speed is None else np.nan_to_num(speed, nan=np.inf)
        end = n - 1
        slow = v < cfg.speed_threshold
        x_top = float(np.max(xs))
        for i in range(onset + 1, n - cfg.rest_frames + 1):
            if xs[i] >= cfg.arrived_fraction * x_top and slow[i : i + cfg.rest_frames].all():
                end = i
                break
        # release: the first frame at/after the end of motion where the hand is no longer in contact
        far = np.nan_to_num(d, nan=np.inf) > cfg.release_distance
        t_stop = next((j for j in range(end, n) if far[j]), end)
        # the hand may open before the object fully rests: never report a stop before the motion ended
        t_stop = int(max(t_stop, end))
        if t_stop >= n:
            t_stop = n - 1
        if hand_motion is not None:  # the sharper cue: the hand moving relative to the object (flow)
            rel = np.asarray(hand_motion, dtype=np.float64)
            moving = np.nan_to_num(rel, nan=0.0) > cfg.hand_flow
            # the hand moving relative to the object before the onset is the approach, unless the hand
            # already held it still for rest_frames and the object now moves (a drawer starting slowly:
            # the tracker lags behind it, not the hand): moves at speed_threshold, or at half of it and
            # speeding up into the onset (drawer_open held-out demo_4: 1.49, 3.1, 7.8 mm into frames 18-20)
            v_pre = np.nan_to_num(speed, nan=0.0) if speed is not None else np.zeros(n)
            still = np.isfinite(rel) & (rel <= cfg.hand_flow)
            before, run, held = [], 0, False
            for j in range(1, onset + 1):
                if moving[j]:
                    if not (held and _starting(v_pre, j, onset, cfg.speed_threshold)):
                        before.append(j)
                        held = False
                    run = 0
                else:
                    run = run + 1 if still[j] else 0
                    held = held or run >= cfg.rest_frames
            if before and before[-1] >= onset - 3 * cfg.max_lead:
                t_start = min(before[-1] + 1, onset)
            step = np.abs(np.diff(np.nan_to_num(x), prepend=0.0)) if speed is None else np.nan_to_num(speed, nan=np.inf)
            x_max = float(np.nanmax(x))
            hand_step = np.zeros(n, dtype=bool) if carried is None else np.asarray(carried, dtype=bool)
            for j in range(onset + 1, n):
                if hand_step[j] and step[j] >= 2 * cfg.speed_threshold:
                    # the step came from the hand, and the resting object moves with it again: the hand is leaving
                    moving[j] = True
                    if j + 1 < n and hand_step[j + 1]:
                        moving[j + 1] = True
                # the hand keeps moving relative to the object in the next frame too (not a one-frame flow
                # glitch), or the resting object moves by itself then: let go, it falls (a cube dropped into a
                # box; the flow of the hand relative to a falling object says nothing)
                nxt_ok = (
                    j + 1 >= n
                    or moving[j + 1]
                    or not np.isfinite(rel[j + 1])
                    or (not hand_step[j + 1] and step[j + 1] >= 2 * cfg.speed_threshold)
                )
                # a release starts from the object at rest (mid-carry flow glitches do not count); after it
                # the object may still fall (a ball dropped into a cup), so only the step before counts
                at_rest = step[j - 1] < 2 * cfg.speed_threshold
                # ... near where it ends up (not the slow start of the carry)
                arrived = np.nan_to_num(x[j - 1]) >= cfg.arrived_fraction * x_max
                if moving[j] and nxt_ok and at_rest and arrived:
                    t_stop = j - 1
                    break
    src = {"t_start": "auto" if t_start is not None else "none", "t_stop": "auto" if t_stop is not None else "none"}
    if cfg.t_start_override is not None:
        t_start, src["t_start"] = int(cfg.t_start_override), "user"
    if cfg.t_stop_override is not None:
        t_stop, src["t_stop"] = int(cfg.t_stop_override), "user"
    if t_start is not None and t_stop is not None and t_stop < t_start:
        if src["t_stop"] == "user":
            t_start = min(t_start, t_stop)
        else:
            t_stop = t_start
    return TimingEstimate(TimeSteps(t_start=t_start, t_stop=t_stop), onset, end, src)
