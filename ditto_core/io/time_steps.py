"""``time_steps.yaml``: grasp timing of a demonstration, as the DITTO dataset writes it.

Keys: ``t_start``, ``t_stop``; the manual overrides ``t_h23_object_manual`` (replaces ``t_start``) and
``t_stop_manual`` (replaces ``t_stop``) when > -1, exactly as the paper's code reads them; and
``redirect_to_other_step: {frame: frame}``, applied to the sampled frames.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ditto_core.errors import InvalidRecording
from ditto_core.io._files import atomic_write_text, read_mapping
from ditto_core.recording import TimeSteps

__all__ = ["TIME_STEPS_FILE", "read_time_steps", "write_time_steps"]

TIME_STEPS_FILE = "time_steps.yaml"
_OVERRIDES = (("t_h23_object_manual", "t_start"), ("t_stop_manual", "t_stop"))


def _frame(path: Path, key: str, value: Any, num_frames: int | None) -> int | None:
    if value is None:
        return None
    try:
        i = int(value)
    except (TypeError, ValueError) as exc:
        raise InvalidRecording(f"{path}: {key} must be a frame index, got {value!r}") from exc
    if i != value and not (isinstance(value, str) and value.strip().lstrip("-").isdigit()):
        raise InvalidRecording(f"{path}: {key} must be an integer frame index, got {value!r}")
    if i < 0:
        return None  # the dataset writes -1 for "not annotated"
    if num_frames is not None and i >= num_frames:
        raise InvalidRecording(f"{path}: {key} = {i} is out of range for {num_frames} frames")
    return i


def read_time_steps(path: Path, num_frames: int | None = None) -> TimeSteps:
    """Parse ``time_steps.yaml`` (overrides applied); frame indices are checked against ``num_frames``."""
    data = read_mapping(path)
    vals: dict[str, int | None] = {k: _frame(path, k, data.get(k), num_frames) for k in ("t_start", "t_stop")}
    for override, target in _OVERRIDES:
        o = _frame(path, override, data.get(override), num_frames)
        if o is not None:
            vals[target] = o
    raw = data.get("redirect_to_other_step") or {}
    if not isinstance(raw, dict):
        raise InvalidRecording(f"{path}: redirect_to_other_step must be a mapping frame -> frame, got {raw!r}")
    redirect: dict[int, int] = {}
    for k, v in raw.items():
        a = _frame(path, "redirect_to_other_step key", k, num_frames)
        b = _frame(path, f"redirect_to_other_step[{k}]", v, num_frames)
        if a is None or b is None:
            raise InvalidRecording(f"{path}: redirect_to_other_step entries must be frame indices, got {k!r}: {v!r}")
        redirect[a] = b
    t_start, t_stop = vals["t_start"], vals["t_stop"]
    if t_start is not None and t_stop is not None and t_stop < t_start:
        raise InvalidRecording(f"{path}: t_stop ({t_stop}) is before t_start ({t_start})")
    return TimeSteps(t_start=t_start, t_stop=t_stop, redirect=redirect)


def write_time_steps(episode_dir: str | Path, time_steps: TimeSteps) -> Path:
    """Write ``time_steps.yaml`` atomically (temp file + rename), keeping unknown keys of an existing file.

    The manual override keys are removed, since the written ``t_start``/``t_stop`` are the decision.
    """
    root = Path(episode_dir)
    path = root / TIME_STEPS_FILE
    data: dict[str, Any] = read_mapping(path) if path.is_file() else {}
    for override, _ in _OVERRIDES:
        data.pop(override, None)
    data["t_start"] = -1 if time_steps.t_start is None else int(time_steps.t_start)
    data["t_stop"] = -1 if time_steps.t_stop is None else int(time_steps.t_stop)
    if time_steps.redirect:
        data["redirect_to_other_step"] = {int(k): int(v) for k, v in sorted(time_steps.redirect.items())}
    else:
        data.pop("redirect_to_other_step", None)
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=True))
    return path
