"""``masks/sources.json``: where each mask (and the timing) of an episode came from.

Kinds of source: ``auto`` (this segmentation), ``prompt`` (this segmentation, steered by user
prompts), ``imported`` (came with the recording: DITTO's ``sam_refined/``/``hands23/``, or mask files
that were there before any manifest) and ``edited`` (a user changed it in the UI). Re-running the
segmentation replaces only ``auto`` masks unless forced, so no user work is lost.

Layout::

    {"version": 1,
     "masks": {"object": {"0": "auto", "1": "edited", ...}, "secondary": {...}, "hand": {...}},
     "time_steps": {"t_start": "auto" | "user" | "imported", "t_stop": ...}}
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from ditto_core.errors import InvalidRecording
from ditto_core.recording import MaskKind

__all__ = ["MaskSource", "SourcesManifest", "SOURCES_FILE", "load_sources", "save_sources", "mark_edited"]

MaskSource = Literal["auto", "prompt", "imported", "edited"]
TimeSource = Literal["auto", "user", "imported", "none"]
SOURCES_FILE = "masks/sources.json"
_MASK_SOURCES = ("auto", "prompt", "imported", "edited")
PROTECTED: frozenset[str] = frozenset({"prompt", "imported", "edited"})


@dataclass
class SourcesManifest:
    """In-memory manifest: ``masks[kind][frame] -> source`` and ``time_steps[key] -> source``."""

    masks: dict[MaskKind, dict[int, str]] = field(default_factory=lambda: {k: {} for k in MaskKind})
    time_steps: dict[str, str] = field(default_factory=dict)
    exists: bool = False  # whether the file was there

    def source(self, kind: MaskKind, frame: int) -> str | None:
        return self.masks[kind].get(int(frame))

    def set(self, kind: MaskKind, frames: Iterable[int], source: str) -> None:
        if source not in _MASK_SOURCES:
            raise ValueError(f"mask source must be one of {', '.join(_MASK_SOURCES)}, got {source!r}")
        for f in frames:
            self.masks[kind][int(f)] = source

    def to_json(self) -> dict:
        return {
            "version": 1,
            "masks": {k.value: {str(f): s for f, s in sorted(v.items())} for k, v in self.masks.items()},
            "time_steps": dict(self.time_steps),
        }


def load_sources(episode_dir: str | Path) -> SourcesManifest:
    """Read ``masks/sources.json`` (an empty manifest when absent)."""
    path = Path(episode_dir) / SOURCES_FILE
    man = SourcesManifest()
    if not path.is_file():
        return man
    try:
        data = json.loads(path.read_text())
        for kind, frames in (data.get("masks") or {}).items():
            k = MaskKind(kind)
            for f, s in frames.items():
                if s not in _MASK_SOURCES:
                    raise ValueError(f"unknown source {s!r}")
                man.masks[k][int(f)] = s
        man.time_steps = {str(k): str(v) for k, v in (data.get("time_steps") or {}).items()}
    except (ValueError, TypeError, AttributeError) as exc:
        raise InvalidRecording(f"{path}: not a valid mask-sources manifest ({exc})") from exc
    man.exists = True
    return man


def save_sources(episode_dir: str | Path, manifest: SourcesManifest) -> Path:
    """Write the manifest atomically (temp file in the same folder + rename)."""
    path = Path(episode_dir) / SOURCES_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".sources.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(manifest.to_json(), fh, indent=1)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def mark_edited(episode_dir: str | Path, kind: MaskKind | str, frames: Iterable[int]) -> None:
    """Record that the user edited these masks (the UI calls this after saving a mask)."""
    man = load_sources(episode_dir)
    man.set(MaskKind(kind), frames, "edited")
    save_sources(episode_dir, man)
