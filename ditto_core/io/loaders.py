"""Loading recordings from disk: the DITTO dataset layout, our ``masks/`` layout, a generic layout, ``.npz``.

Layouts of an episode directory (auto-detected, see ``docs/core.md``):

- **DITTO dataset**: ``rgb/%05d.png``, ``depth/%05d.npy`` (float32 metres, (H, W, 1)), ``intrinsics.yaml``
  (``f_x f_y c_x c_y``), optional ``time_steps.yaml``, optional ``images.np.npz`` (``rgbs_left``, ``depths``)
  used for whatever the per-frame folders lack, masks in ``sam_refined/`` and ``hands23/``.
- **Ours**: any of these plus ``masks/{object,secondary,hand}/%05d.png``, which win over the others.
- **Generic**: ``depth/%05d.png`` (16-bit millimetres), RGB as ``rgb/%05d.{png,jpg}`` or one ``rgb.mp4``,
  ``intrinsics.yaml`` or ``intrinsics.json`` (``fx fy cx cy`` or a 3x3 ``K``).

A ``.npz`` file holds arrays ``rgb`` (N, H, W, 3) uint8, ``depth`` (N, H, W) float metres (or uint16 mm),
intrinsics as ``K`` (3, 3) or ``intrinsics`` (fx, fy, cx, cy), optional ``mask_object``/``mask_secondary``/
``mask_hand`` (N, H, W) and ``t_start``/``t_stop``. Pickled arrays are refused everywhere.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import yaml

from ditto_core.camera import Intrinsics
from ditto_core.errors import InvalidRecording
from ditto_core.io._files import IMAGE_SUFFIXES, read_depth_png_mm, read_npy, read_rgb
from ditto_core.io.intrinsics import find_intrinsics_file, read_intrinsics
from ditto_core.io.masks import MASKS_DIR, make_mask_loader
from ditto_core.io.time_steps import TIME_STEPS_FILE, read_time_steps
from ditto_core.recording import MaskKind, Recording, TimeSteps

__all__ = ["load_recording", "detect_layout", "save_npz", "save_episode", "ARCHIVE_FILE"]

ARCHIVE_FILE = "images.np.npz"
_RGB_KEYS = ("rgb", "rgbs", "rgbs_left")
_DEPTH_KEYS = ("depth", "depths")


def _numbered(folder: Path, suffixes: tuple[str, ...]) -> list[Path]:
    """Files ``%05d.<suffix>`` in ``folder``, in frame order; numbering must be 0..N-1 without gaps."""
    if not folder.is_dir():
        return []
    files = [p for p in folder.iterdir() if p.suffix.lower() in suffixes and p.is_file()]
    bad = [p.name for p in files if not p.stem.isdigit()]
    if bad:
        raise InvalidRecording(f"{folder}: file names must be frame numbers like 00000{suffixes[0]}, found {bad[0]}")
    files.sort(key=lambda p: int(p.stem))
    for i, p in enumerate(files):
        if int(p.stem) != i:
            raise InvalidRecording(f"{folder}: frame {i} is missing (frames must be numbered 0..N-1, found {p.name})")
    return files


class _Archive:
    """Lazy, cached access to the arrays of an ``.npz`` file, with pickles refused."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._npz = np.load(str(path), allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InvalidRecording(f"{path}: not a readable .npz archive ({exc})") from exc
        self._cache: dict[str, np.ndarray] = {}

    def keys(self) -> list[str]:
        return list(self._npz.files)

    def __contains__(self, key: object) -> bool:
        return key in self._npz.files

    def first(self, keys: tuple[str, ...]) -> str | None:
        return next((k for k in keys if k in self._npz.files), None)

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._cache:
            try:
                self._cache[key] = np.asarray(self._npz[key])
            except ValueError as exc:
                raise InvalidRecording(
                    f"{self.path}: array {key!r} is pickled (object dtype); pickles are refused: {exc}"
                ) from exc
        return self._cache[key]


def _depth_array(d: np.ndarray, where: str) -> np.ndarray:
    """(H, W) float32 metres, NaN where invalid, from float metres or uint16 millimetres."""
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise InvalidRecording(f"{where}: depth must be (H, W) or (H, W, 1), got shape {d.shape}")
    if d.dtype == np.uint16:
        out = d.astype(np.float32) / 1000.0
    elif np.issubdtype(d.dtype, np.floating):
        out = d.astype(np.float32)
    else:
        raise InvalidRecording(f"{where}: depth must be float metres or uint16 millimetres, got dtype {d.dtype}")
    return np.where(np.isfinite(out) & (out > 0), out, np.nan).astype(np.float32)


def _rgb_array(img: np.ndarray, where: str) -> np.ndarray:
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise InvalidRecording(f"{where}: rgb must be (H, W, 3) uint8, got shape {img.shape} dtype {img.dtype}")
    return img


def _decode_video(path: Path) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    frames = []
    try:
        if not cap.isOpened():
            raise InvalidRecording(f"{path}: unreadable video (cannot open)")
        while True:
            ok, bgr = cap.read()
            if not ok:
                break
            frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()
    if not frames:
        raise InvalidRecording(f"{path}: unreadable video (no frames decoded)")
    return np.stack(frames)


def detect_layout(path: str | Path) -> str:
    """``"npz"``, ``"ours"`` (a ``masks/`` folder), ``"ditto"`` (npy depth or images.np.npz) or ``"generic"``."""
    p = Path(path)
    if p.is_file():
        if p.suffix.lower() == ".npz":
            return "npz"
        raise InvalidRecording(f"{p}: unsupported file type; expected an episode directory or a .npz file")
    if not p.is_dir():
        raise InvalidRecording(f"{p}: no such file or directory")
    if (p / MASKS_DIR).is_dir():
        return "ours"
    if _numbered(p / "depth", (".npy",)) or (p / ARCHIVE_FILE).is_file():
        return "ditto"
    return "generic"


def load_recording(path: str | Path) -> Recording:
    """Load a recording from an episode directory (DITTO, ours, generic) or a ``.npz`` file.

    Raises:
        InvalidRecording: the file or directory is malformed; the message names the file and the problem.
    """
    p = Path(path)
    layout = detect_layout(p)
    if layout == "npz":
        return _load_npz(p)
    return _load_directory(p, layout)


def _load_directory(root: Path, layout: str) -> Recording:
    src = str(root)
    archive = _Archive(root / ARCHIVE_FILE) if (root / ARCHIVE_FILE).is_file() else None

    # RGB: per-frame images, else rgb.mp4, else the archive.
    rgb_files = _numbered(root / "rgb", IMAGE_SUFFIXES)
    load_rgb_raw: Callable[[int], np.ndarray]
    if rgb_files:
        n_rgb, rgb_name = len(rgb_files), f"{root / 'rgb'}"
        load_rgb_raw = lambda i: read_rgb(rgb_files[i])  # noqa: E731
        rgb_where: Callable[[int], str] = lambda i: str(rgb_files[i])  # noqa: E731
    elif (root / "rgb.mp4").is_file():
        video = _decode_video(root / "rgb.mp4")
        n_rgb, rgb_name = len(video), str(root / "rgb.mp4")
        load_rgb_raw = lambda i: video[i]  # noqa: E731
        rgb_where = lambda i: f"{root / 'rgb.mp4'} frame {i}"  # noqa: E731
    elif archive is not None and archive.first(_RGB_KEYS):
        key = archive.first(_RGB_KEYS)
        assert key is not None
        n_rgb, rgb_name = len(archive[key]), f"{archive.path}[{key}]"
        load_rgb_raw = lambda i: archive[key][i]  # noqa: E731
        rgb_where = lambda i: f"{archive.path}[{key}][{i}]"  # noqa: E731
    else:
        raise InvalidRecording(f"{root}: no RGB frames: expected rgb/%05d.png (or .jpg), rgb.mp4 or {ARCHIVE_FILE}")

    # Depth: per-frame .npy (metres) or 16-bit PNG (mm), else the archive.
    npy_files = _numbered(root / "depth", (".npy",))
    png_files = [] if npy_files else _numbered(root / "depth", (".png",))
    load_depth_raw: Callable[[int], np.ndarray]
    if npy_files:
        n_depth, depth_name = len(npy_files), str(root / "depth")
        load_depth_raw = lambda i: _depth_array(read_npy(npy_files[i]), str(npy_files[i]))  # noqa: E731
        depth_where: Callable[[int], str] = lambda i: str(npy_files[i])  # noqa: E731
    elif png_files:
        n_depth, depth_name = len(png_files), str(root / "depth")
        load_depth_raw = lambda i: read_depth_png_mm(png_files[i])  # noqa: E731
        depth_where = lambda i: str(png_files[i])  # noqa: E731
    elif archive is not None and archive.first(_DEPTH_KEYS):
        dkey = archive.first(_DEPTH_KEYS)
        assert dkey is not None
        n_depth, depth_name = len(archive[dkey]), f"{archive.path}[{dkey}]"
        load_depth_raw = lambda i: _depth_array(archive[dkey][i], f"{archive.path}[{dkey}][{i}]")  # noqa: E731
        depth_where = lambda i: f"{archive.path}[{dkey}][{i}]"  # noqa: E731
    else:
        raise InvalidRecording(
            f"{root}: no depth frames: expected depth/%05d.npy (metres), depth/%05d.png (16-bit mm) or {ARCHIVE_FILE}"
        )

    if n_rgb != n_depth:
        raise InvalidRecording(
            f"{root}: frame count mismatch: {n_rgb} rgb frames ({rgb_name}) but {n_depth} depth frames ({depth_name})"
        )
    if n_rgb == 0:
        raise InvalidRecording(f"{root}: the recording has no frames")

    rgb0 = _rgb_array(load_rgb_raw(0), rgb_where(0))
    h, w = rgb0.shape[:2]
    d0 = load_depth_raw(0)
    if d0.shape != (h, w):
        raise InvalidRecording(
            f"{root}: size mismatch: {rgb_where(0)} is {w}x{h} but {depth_where(0)} is {d0.shape[1]}x{d0.shape[0]}"
        )
    intrinsics = read_intrinsics(find_intrinsics_file(root), w, h)

    @lru_cache(maxsize=32)
    def load_rgb(i: int) -> np.ndarray:
        img = _rgb_array(load_rgb_raw(i), rgb_where(i))
        if img.shape[:2] != (h, w):
            raise InvalidRecording(f"{rgb_where(i)}: image is {img.shape[1]}x{img.shape[0]}, expected {w}x{h}")
        return img

    @lru_cache(maxsize=32)
    def load_depth(i: int) -> np.ndarray:
        d = load_depth_raw(i)
        if d.shape != (h, w):
            raise InvalidRecording(
                f"{depth_where(i)}: size mismatch: depth is {d.shape[1]}x{d.shape[0]}, rgb is {w}x{h}"
            )
        return d

    ts_path = root / TIME_STEPS_FILE
    time_steps = read_time_steps(ts_path, n_rgb) if ts_path.is_file() else TimeSteps()
    return Recording(
        intrinsics=intrinsics,
        num_frames=n_rgb,
        time_steps=time_steps,
        load_rgb=lambda i: load_rgb(i).copy(),
        load_depth=lambda i: load_depth(i).copy(),
        load_mask=make_mask_loader(root, (h, w)),
        source=src,
        layout=layout,
    )


def _load_npz(path: Path) -> Recording:
    arc = _Archive(path)
    rkey, dkey = arc.first(_RGB_KEYS), arc.first(_DEPTH_KEYS)
    if rkey is None or dkey is None:
        raise InvalidRecording(f"{path}: expected arrays 'rgb' and 'depth', found {sorted(arc.keys())}")
    rgb, depth = arc[rkey], arc[dkey]
    if rgb.ndim == 3 and rgb.shape[-1] == 3:
        rgb = rgb[None]
    if depth.ndim == 2 or (depth.ndim == 3 and depth.shape[-1] == 1 and rgb.shape[0] == 1 and depth.shape[0] != 1):
        depth = depth[None]
    if depth.dtype == np.uint16:
        depth = depth.astype(np.float32) / 1000.0
    if rgb.ndim != 4 or depth.ndim not in (3, 4):
        raise InvalidRecording(
            f"{path}: rgb must be (N, H, W, 3) and depth (N, H, W), got {rgb.shape} and {depth.shape}"
        )
    if rgb.shape[0] != depth.shape[0]:
        raise InvalidRecording(
            f"{path}: frame count mismatch: {rgb.shape[0]} rgb frames but {depth.shape[0]} depth frames"
        )
    h, w = rgb.shape[1:3]
    if "K" in arc:
        K = np.asarray(arc["K"], dtype=np.float64)
        if K.shape != (3, 3):
            raise InvalidRecording(f"{path}: K must be 3x3, got shape {K.shape}")
        vals = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    elif "intrinsics" in arc:
        vals = list(np.asarray(arc["intrinsics"], dtype=np.float64).reshape(-1))
        if len(vals) != 4:
            raise InvalidRecording(f"{path}: intrinsics must be (fx, fy, cx, cy), got {len(vals)} numbers")
    else:
        raise InvalidRecording(f"{path}: no intrinsics: expected an array 'K' (3x3) or 'intrinsics' (fx, fy, cx, cy)")
    if not np.all(np.isfinite(vals)):
        raise InvalidRecording(f"{path}: non-finite intrinsics: fx, fy, cx, cy = {[float(v) for v in vals]}")
    intr = Intrinsics(float(vals[0]), float(vals[1]), float(vals[2]), float(vals[3]), int(w), int(h))
    masks: dict[MaskKind | str, dict[int, np.ndarray]] = {}
    for kind in MaskKind:
        key = f"mask_{kind.value}"
        if key in arc:
            m = arc[key]
            if m.shape[:3] != rgb.shape[:3]:
                raise InvalidRecording(f"{path}: {key} must be (N, H, W) = {rgb.shape[:3]}, got {m.shape}")
            masks[kind] = {i: m[i].astype(bool) for i in range(m.shape[0]) if m[i].any()}
    ts = TimeSteps(
        t_start=int(arc["t_start"]) if "t_start" in arc and int(arc["t_start"]) >= 0 else None,
        t_stop=int(arc["t_stop"]) if "t_stop" in arc and int(arc["t_stop"]) >= 0 else None,
    )
    try:
        return Recording.from_arrays(rgb, depth, intr, masks, ts, source=str(path), layout="npz")
    except InvalidRecording as exc:
        msg = str(exc)
        raise InvalidRecording(msg if msg.startswith(str(path)) else f"{path}: {msg}") from exc


def save_npz(path: str | Path, recording: Recording, frames: list[int] | None = None) -> Path:
    """Write (some frames of) a recording as a ``.npz`` file that :func:`load_recording` reads back."""
    idx = list(range(recording.num_frames)) if frames is None else list(frames)
    K = recording.intrinsics
    arrays: dict[str, np.ndarray] = {
        "rgb": np.stack([recording.rgb(i) for i in idx]),
        "depth": np.stack([recording.depth(i) for i in idx]).astype(np.float32),
        "K": K.K,
    }
    for kind in MaskKind:
        ms = [recording.mask(kind, i) for i in idx]
        if any(m is not None for m in ms):
            arrays[f"mask_{kind.value}"] = np.stack(
                [m if m is not None else np.zeros((K.height, K.width), bool) for m in ms]
            )
    ts = recording.time_steps
    if ts.t_start is not None and frames is None:
        arrays["t_start"] = np.array(ts.t_start)
    if ts.t_stop is not None and frames is None:
        arrays["t_stop"] = np.array(ts.t_stop)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(str(p), **arrays)  # type: ignore[arg-type]
    return p


def save_episode(out_dir: str | Path, recording: Recording) -> Path:
    """Write a recording as an episode directory in the DITTO layout plus our ``masks/`` (which
    :func:`load_recording` reads back as layout ``"ours"``): ``rgb/%05d.png``, ``depth/%05d.npy`` (float32
    metres, (H, W, 1), NaN invalid), ``intrinsics.yaml``, ``time_steps.yaml`` and the masks present."""
    from ditto_core.io._files import atomic_write_bytes, atomic_write_text
    from ditto_core.io.masks import write_masks
    from ditto_core.io.time_steps import write_time_steps

    root = Path(out_dir)
    (root / "rgb").mkdir(parents=True, exist_ok=True)
    (root / "depth").mkdir(parents=True, exist_ok=True)
    masks: dict[MaskKind, dict[int, np.ndarray]] = {k: {} for k in MaskKind}
    for i in range(recording.num_frames):
        ok, buf = cv2.imencode(".png", cv2.cvtColor(recording.rgb(i), cv2.COLOR_RGB2BGR))
        if not ok:  # pragma: no cover
            raise InvalidRecording(f"could not encode rgb frame {i}")
        atomic_write_bytes(root / "rgb" / f"{i:05d}.png", buf.tobytes())
        np.save(root / "depth" / f"{i:05d}.npy", recording.depth(i).astype(np.float32)[..., None])
        for kind in MaskKind:
            m = recording.mask(kind, i)
            if m is not None:
                masks[kind][i] = m
    K = recording.intrinsics
    atomic_write_text(root / "intrinsics.yaml", yaml.safe_dump({"f_x": K.fx, "f_y": K.fy, "c_x": K.cx, "c_y": K.cy}))
    ts = recording.time_steps
    if ts.t_start is not None or ts.t_stop is not None or ts.redirect:
        write_time_steps(root, ts)
    for kind, frames in masks.items():
        if frames:
            write_masks(root, kind, frames)
    return root
