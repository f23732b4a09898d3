"""Recordings on disk: loaders for the DITTO dataset, our ``masks/`` layout, a generic layout and ``.npz``,
and atomic writers for masks and time steps. The only place of ``ditto_core`` that touches files."""

from ditto_core.io.loaders import ARCHIVE_FILE, detect_layout, load_recording, save_episode, save_npz
from ditto_core.io.masks import MASKS_DIR, mask_path, write_masks
from ditto_core.io.time_steps import TIME_STEPS_FILE, read_time_steps, write_time_steps

__all__ = [
    "ARCHIVE_FILE",
    "MASKS_DIR",
    "TIME_STEPS_FILE",
    "detect_layout",
    "load_recording",
    "mask_path",
    "read_time_steps",
    "save_episode",
    "save_npz",
    "write_masks",
    "write_time_steps",
]
