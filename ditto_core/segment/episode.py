"""Segment an episode directory and write its masks and ``time_steps.yaml`` (CLI and API job).

Writes ``masks/{object,secondary,hand}/%05d.png`` and ``time_steps.yaml`` with the core's writers,
and keeps ``masks/sources.json`` up to date. Without ``force`` it never replaces a mask whose source
is ``imported``, ``edited`` or ``prompt`` (unless new prompts of that kind are given), nor masks of
DITTO's own layouts (``sam_refined/``, ``hands23/``: ours would shadow them), nor user or imported
timing; it reports what it kept.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import yaml

from ditto_core.recording import MaskKind, TimeSteps
from ditto_core.segment.pipeline import SegmentationReport, SegmentConfig, segment_recording
from ditto_core.segment.prompts import Prompt
from ditto_core.segment.report import frame_ranges
from ditto_core.segment.sources import PROTECTED, load_sources, save_sources

__all__ = ["EpisodeSegmentation", "segment_episode", "imported_kinds"]


@dataclass(frozen=True)
class EpisodeSegmentation:
    """What :func:`segment_episode` did.

    Attributes:
        written: kind -> number of mask files written.
        kept: kind -> frames whose existing (protected) masks were kept.
        time_steps: the timing now in ``time_steps.yaml``.
        time_sources: ``{"t_start": ..., "t_stop": ...}`` auto | user | imported | none.
        report: the segmentation report.
    """

    written: dict[MaskKind, int]
    kept: dict[MaskKind, list[int]]
    time_steps: TimeSteps
    time_sources: dict[str, str]
    report: SegmentationReport
    messages: list[str] = field(default_factory=list)


def imported_kinds(episode_dir: Path) -> set[MaskKind]:
    """Mask kinds the episode brings in DITTO's layouts (``sam_refined/``, ``hands23/``)."""
    out: set[MaskKind] = set()
    sam = episode_dir / "sam_refined"
    if sam.is_dir():
        if any(sam.glob("object_seg_*.png")):
            out.add(MaskKind.OBJECT)
        if any(sam.glob("container_seg_*.png")):
            out.add(MaskKind.SECONDARY)
    for code, kind in (("2", MaskKind.HAND), ("3", MaskKind.OBJECT), ("5", MaskKind.SECONDARY)):
        if any(episode_dir.glob(f"hands23/*/masks/{code}_*_*.png")):
            out.add(kind)
    return out


def _raw_time_steps(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError:
        return {}
    return data if isinstance(data, dict) else {}


def _frame_or_none(v: object) -> int | None:
    try:
        i = int(v)  # type: ignore[call-overload]
    except (TypeError, ValueError):
        return None
    return i if i >= 0 else None


def segment_episode(
    episode_dir: str | Path,
    *,
    prompts: Sequence[Prompt] = (),
    force: bool = False,
    config: SegmentConfig | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> EpisodeSegmentation:
    """Segment the episode in ``episode_dir`` and write masks + timing (see module docstring)."""
    from ditto_core.io import load_recording, write_masks, write_time_steps

    root = Path(episode_dir)
    rec = load_recording(root)
    man = load_sources(root)
    cfg = config or SegmentConfig()
    messages: list[str] = []

    # timing the user (or the dataset) decided wins unless forced
    raw = _raw_time_steps(root / "time_steps.yaml")
    overrides: dict[str, int | None] = {"t_start": None, "t_stop": None}
    time_src: dict[str, str] = {}
    if not force:
        for key, manual in (("t_start", "t_h23_object_manual"), ("t_stop", "t_stop_manual")):
            v_manual = _frame_or_none(raw.get(manual))
            v = _frame_or_none(raw.get(key))
            src = man.time_steps.get(key)
            if v_manual is not None:
                overrides[key], time_src[key] = v_manual, "user"
            elif v is not None and src in ("user", "imported"):
                overrides[key], time_src[key] = v, src
            elif v is not None and not man.exists:  # came with the recording (dataset annotation, benchmark)
                overrides[key], time_src[key] = v, "imported"
        kept_t = [k for k in ("t_start", "t_stop") if overrides[k] is not None]
        if kept_t:
            messages.append(
                f"kept the {' and '.join(kept_t)} already in time_steps.yaml "
                f"({', '.join(time_src[k] for k in kept_t)}); use --force to re-estimate"
            )
    timing = replace(cfg.timing, t_start_override=overrides["t_start"], t_stop_override=overrides["t_stop"])
    result = segment_recording(rec, replace(cfg, timing=timing), prompts=prompts, progress=progress)

    imported = imported_kinds(root)
    prompted = {p.kind for p in prompts}
    written: dict[MaskKind, int] = {}
    kept: dict[MaskKind, list[int]] = {}
    for kind in MaskKind:
        frames = result.masks[kind]
        if kind in imported and not force:
            kept[kind] = sorted(frames)
            written[kind] = 0
            messages.append(f"kept the imported {kind.value} masks of the DITTO layout; use --force to replace them")
            continue
        existing_dir = root / "masks" / kind.value
        to_write = {}
        kept_k = []
        for f, m in frames.items():
            src = man.source(kind, f)
            exists = (existing_dir / f"{f:05d}.png").is_file()
            if src is None and exists:
                src = "imported"  # a mask file nobody recorded: treat as the user's
                man.set(kind, [f], "imported")
            protected = src in PROTECTED and not (src == "prompt" and kind in prompted)
            if exists and protected and not force:
                kept_k.append(f)
                continue
            to_write[f] = m
        if to_write:
            write_masks(root, kind, to_write)
            man.set(kind, to_write, "prompt" if kind in prompted else "auto")
        written[kind] = len(to_write)
        kept[kind] = sorted(kept_k)
        if kept_k:
            messages.append(
                f"kept {len(kept_k)} {kind.value} mask(s) that are imported or edited "
                f"(frames {frame_ranges(kept_k)}); use --force to overwrite them"
            )
    ts = result.time_steps
    srcs: dict[str, str] = {**result.report.timing.source, **time_src}
    write_time_steps(root, TimeSteps(t_start=ts.t_start, t_stop=ts.t_stop, redirect=rec.time_steps.redirect))
    man.time_steps = srcs
    save_sources(root, man)
    return EpisodeSegmentation(
        written=written, kept=kept, time_steps=ts, time_sources=srcs, report=result.report, messages=messages
    )
