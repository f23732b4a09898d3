"""The in-memory view of one RGB-D recording (a demonstration or a live observation).

Frames are loaded lazily through the loader's callables so that a 300-frame episode does not sit
in memory at once; ``ditto_core.io`` builds these from files, tests and the simulator build them
from arrays with :meth:`Recording.from_arrays`.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from ditto_core.camera import Intrinsics
from ditto_core.errors import InvalidRecording

__all__ = ["MaskKind", "TimeSteps", "Recording"]


class MaskKind(str, Enum):
    """The three mask kinds of a demonstration."""

    OBJECT = "object"
    SECONDARY = "secondary"
    HAND = "hand"


@dataclass(frozen=True)
class TimeSteps:
    """Grasp timing of a demonstration, frame indices into the recording.

    ``t_start``: the hand is in contact with the object (grasp start); ``t_stop``: release.
    ``redirect``: frame -> frame replacements (the dataset's ``redirect_to_other_step``).
    ``None`` means unknown (a whole recording or segmentation decides).
    """

    t_start: int | None = None
    t_stop: int | None = None
    redirect: Mapping[int, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Recording:
    """An RGB-D recording with lazily loaded frames.

    Attributes:
        intrinsics: camera intrinsics, image size ``(width, height)``.
        num_frames: number of frames; frame 0 is the hand-free start image of a demonstration.
        time_steps: grasp timing (may be empty).
        load_rgb: ``i -> (H, W, 3) uint8`` RGB image.
        load_depth: ``i -> (H, W) float32`` depth in metres; invalid pixels are NaN.
        load_mask: ``(kind, i) -> (H, W) bool`` mask, or ``None`` when the recording has none.
        source: where it came from (a path or a description), for messages.
        layout: which layout the loader recognised (``ditto``, ``ours``, ``generic``, ``npz``, ``arrays``).
    """

    intrinsics: Intrinsics
    num_frames: int
    time_steps: TimeSteps
    load_rgb: Callable[[int], np.ndarray]
    load_depth: Callable[[int], np.ndarray]
    load_mask: Callable[[MaskKind, int], np.ndarray | None]
    source: str = "<arrays>"
    layout: str = "arrays"

    def _check_index(self, i: int) -> int:
        if not 0 <= int(i) < self.num_frames:
            raise InvalidRecording(f"{self.source}: frame {i} out of range 0..{self.num_frames - 1}")
        return int(i)

    def rgb(self, i: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB of frame i."""
        return self.load_rgb(self._check_index(i))

    def depth(self, i: int) -> np.ndarray:
        """(H, W) float32 depth of frame i in metres, NaN where invalid."""
        return self.load_depth(self._check_index(i))

    def mask(self, kind: MaskKind | str, i: int) -> np.ndarray | None:
        """(H, W) bool mask of ``kind`` at frame i, or None when absent."""
        return self.load_mask(MaskKind(kind), self._check_index(i))

    def require_mask(self, kind: MaskKind | str, i: int) -> np.ndarray:
        """Like :meth:`mask` but raises :class:`InvalidRecording` when absent or empty."""
        m = self.mask(kind, i)
        if m is None:
            raise InvalidRecording(
                f"{self.source}: no {MaskKind(kind).value} mask for frame {i} "
                "(segment the recording first: `ditto segment EPISODE_DIR`, or draw the mask in the web UI)"
            )
        if not m.any():
            raise InvalidRecording(f"{self.source}: the {MaskKind(kind).value} mask of frame {i} is empty")
        return m

    def with_mask_cache(self, size: int = 64) -> Recording:
        """The same recording with its last ``size`` loaded masks kept (read-only views, least recently used
        dropped first): extraction asks for the same frame's masks many times (a 640x480 PNG decode each)."""
        memo: OrderedDict[tuple[MaskKind, int], np.ndarray | None] = OrderedDict()
        load = self.load_mask

        def _mask(kind: MaskKind, i: int) -> np.ndarray | None:
            key = (kind, i)
            if key in memo:
                memo.move_to_end(key)
                return memo[key]
            m = load(kind, i)
            if m is not None:
                m = m.view()
                m.flags.writeable = False
            memo[key] = m
            if len(memo) > size:
                memo.popitem(last=False)
            return m

        return replace(self, load_mask=_mask)

    @classmethod
    def from_arrays(
        cls,
        rgb: np.ndarray,
        depth: np.ndarray,
        intrinsics: Intrinsics,
        masks: Mapping[MaskKind | str, Mapping[int, np.ndarray]] | None = None,
        time_steps: TimeSteps | None = None,
        source: str = "<arrays>",
        layout: str = "arrays",
    ) -> Recording:
        """Wrap arrays: rgb (N, H, W, 3) uint8, depth (N, H, W) or (N, H, W, 1) float metres."""
        rgb = np.asarray(rgb)
        depth = np.asarray(depth, dtype=np.float32)
        if depth.ndim == 4 and depth.shape[-1] == 1:
            depth = depth[..., 0]
        if rgb.ndim != 4 or rgb.shape[-1] != 3:
            raise InvalidRecording(f"{source}: rgb must be (N, H, W, 3), got shape {rgb.shape}")
        if depth.ndim != 3:
            raise InvalidRecording(f"{source}: depth must be (N, H, W), got shape {depth.shape}")
        if rgb.shape[0] != depth.shape[0]:
            raise InvalidRecording(f"{source}: {rgb.shape[0]} rgb frames but {depth.shape[0]} depth frames")
        if rgb.shape[1:3] != depth.shape[1:3]:
            raise InvalidRecording(
                f"{source}: rgb is {rgb.shape[2]}x{rgb.shape[1]} but depth is {depth.shape[2]}x{depth.shape[1]}"
            )
        if (intrinsics.width, intrinsics.height) != (rgb.shape[2], rgb.shape[1]):
            raise InvalidRecording(
                f"{source}: intrinsics are for {intrinsics.width}x{intrinsics.height} "
                f"but images are {rgb.shape[2]}x{rgb.shape[1]}"
            )
        if rgb.dtype != np.uint8:
            raise InvalidRecording(f"{source}: rgb must be uint8, got {rgb.dtype}")
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float32)
        mm: dict[MaskKind, dict[int, np.ndarray]] = {}
        for k, frames in (masks or {}).items():
            mm[MaskKind(k)] = {int(i): np.asarray(m, dtype=bool) for i, m in frames.items()}

        def _mask(kind: MaskKind, i: int) -> np.ndarray | None:
            return mm.get(kind, {}).get(i)

        return cls(
            intrinsics=intrinsics,
            num_frames=int(rgb.shape[0]),
            time_steps=time_steps or TimeSteps(),
            load_rgb=lambda i: rgb[i],
            load_depth=lambda i: depth[i],
            load_mask=_mask,
            source=source,
            layout=layout,
        )
