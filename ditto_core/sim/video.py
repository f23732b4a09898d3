"""MP4 videos of a run (H.264 through imageio-ffmpeg's bundled ffmpeg binary)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ditto_core.errors import SimulationError

__all__ = ["write_mp4", "is_mp4"]


def write_mp4(frames: Sequence[np.ndarray], path: str | Path, *, fps: float = 20.0) -> Path:
    """Write (H, W, 3) uint8 frames (H, W multiples of 16 avoid rescaling) as an H.264 MP4 at ``fps``."""
    import imageio.v2 as imageio

    if len(frames) == 0:
        raise SimulationError(f"no frames to write to {path}")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.stem + ".part.mp4")
    try:
        with imageio.get_writer(
            tmp,
            fps=fps,
            codec="libx264",
            quality=6,
            macro_block_size=16,
            pixelformat="yuv420p",
            ffmpeg_log_level="error",
        ) as w:
            for f in frames:
                w.append_data(np.ascontiguousarray(f, dtype=np.uint8))  # type: ignore[attr-defined]
    except Exception as exc:  # noqa: BLE001 - ffmpeg reports many error kinds
        tmp.unlink(missing_ok=True)
        raise SimulationError(f"could not write the video {p}: {exc}") from exc
    tmp.replace(p)
    return p


def is_mp4(path: str | Path) -> bool:
    """True when the file starts with an ISO-BMFF ``ftyp`` box (bytes 4..8)."""
    p = Path(path)
    if not p.is_file():
        return False
    with p.open("rb") as fh:
        head = fh.read(12)
    return len(head) >= 8 and head[4:8] == b"ftyp"
