"""Receiving uploads safely: streamed multipart parsing with a size limit, and zip extraction that
refuses zip-slip entries, links, bombs (entry count, total size, compression ratio) and archives whose
headers lie about their sizes. Nothing here trusts a request-supplied name as a path.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
import zipfile
import zlib
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, BinaryIO, Literal

from python_multipart.multipart import MultipartParser, parse_options_header

from server.errors import BadUpload, PayloadTooLarge, RequestInvalid, UnsupportedMediaType
from server.settings import Settings

__all__ = ["SavedUpload", "receive_upload", "classify_upload", "check_zip", "safe_extract", "episode_root"]

UploadKind = Literal["zip", "npz"]
_ZIP_TYPES = {"application/zip", "application/x-zip-compressed", "application/x-zip", "multipart/x-zip"}
_NPZ_TYPES = {"application/x-npz", "application/npz"}
_GENERIC_TYPES = {"application/octet-stream", ""}
_JUNK = {"__MACOSX", ".DS_Store", "Thumbs.db"}
_CHUNK = 1 << 20


@dataclass(frozen=True)
class SavedUpload:
    """The ``file`` part of a multipart request, saved to ``path`` (a private temp file)."""

    path: Path
    filename: str
    content_type: str
    size: int

    def cleanup(self) -> None:
        self.path.unlink(missing_ok=True)


async def receive_upload(
    headers: dict[str, str], body: AsyncIterator[bytes], *, settings: Settings, field: str = "file"
) -> SavedUpload:
    """Stream a ``multipart/form-data`` body to a temp file under the data dir, enforcing the limit.

    Raises:
        UnsupportedMediaType: not multipart.
        PayloadTooLarge: more than ``settings.max_upload_bytes`` (checked on Content-Length and while streaming).
        RequestInvalid: no ``field`` part with a filename.
    """
    ctype, params = parse_options_header(headers.get("content-type", ""))
    if ctype != b"multipart/form-data" or b"boundary" not in params:
        raise UnsupportedMediaType(
            f"expected a multipart/form-data request with a '{field}' field (a .zip or .npz file), "
            f"got content type {headers.get('content-type') or 'none'!r}"
        )
    limit = settings.max_upload_bytes
    too_large = f"upload exceeds the limit of {limit} bytes (DITTO_MAX_UPLOAD_BYTES)"
    length = headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > limit + 64 * 1024:
        raise PayloadTooLarge(too_large)

    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    state: dict[str, Any] = {"field": b"", "value": b"", "headers": {}, "target": None, "size": 0}
    saved: dict[str, object] = {}
    out: list[BinaryIO] = []
    tmp_path: list[Path] = []

    def on_part_begin() -> None:
        state["headers"] = {}
        state["target"] = None

    def on_header_field(data: bytes, start: int, end: int) -> None:
        state["field"] = bytes(state["field"]) + data[start:end]  # type: ignore[arg-type]

    def on_header_value(data: bytes, start: int, end: int) -> None:
        state["value"] = bytes(state["value"]) + data[start:end]  # type: ignore[arg-type]

    def on_header_end() -> None:
        hdrs = state["headers"]
        assert isinstance(hdrs, dict)
        hdrs[bytes(state["field"]).lower()] = bytes(state["value"])  # type: ignore[arg-type]
        state["field"] = b""
        state["value"] = b""

    def on_headers_finished() -> None:
        hdrs = state["headers"]
        assert isinstance(hdrs, dict)
        _, disp = parse_options_header(hdrs.get(b"content-disposition", b""))
        name = disp.get(b"name", b"").decode("utf-8", "replace")
        if name == field and b"filename" in disp and not out:
            fd, p = tempfile.mkstemp(prefix="upload-", dir=settings.tmp_dir)
            out.append(os.fdopen(fd, "wb"))
            tmp_path.append(Path(p))
            saved["filename"] = disp[b"filename"].decode("utf-8", "replace")
            saved["content_type"] = hdrs.get(b"content-type", b"").decode("latin-1").strip().lower()
            state["target"] = out[0]

    def on_part_data(data: bytes, start: int, end: int) -> None:
        target = state["target"]
        if target is None:
            return
        n = int(state["size"]) + (end - start)  # type: ignore[call-overload]
        if n > limit:
            raise PayloadTooLarge(too_large)
        state["size"] = n
        target.write(data[start:end])  # type: ignore[attr-defined]

    def on_part_end() -> None:
        state["target"] = None

    parser = MultipartParser(
        params[b"boundary"],
        {
            "on_part_begin": on_part_begin,
            "on_header_field": on_header_field,
            "on_header_value": on_header_value,
            "on_header_end": on_header_end,
            "on_headers_finished": on_headers_finished,
            "on_part_data": on_part_data,
            "on_part_end": on_part_end,
        },
        max_size=limit + 64 * 1024,
    )
    try:
        async for chunk in body:
            parser.write(chunk)
        parser.finalize()
    except PayloadTooLarge:
        _discard(out, tmp_path)
        raise
    except Exception as exc:  # a malformed multipart body
        _discard(out, tmp_path)
        raise BadUpload(f"malformed multipart body: {exc}") from None
    if not out:
        raise RequestInvalid(f"missing multipart field '{field}' with a file (a .zip or .npz)")
    out[0].close()
    return SavedUpload(
        path=tmp_path[0],
        filename=str(saved.get("filename", "")),
        content_type=str(saved.get("content_type", "")),
        size=int(state["size"]),  # type: ignore[call-overload]
    )


def _discard(out: list[BinaryIO], paths: list[Path]) -> None:
    for f in out:
        with contextlib.suppress(Exception):
            f.close()
    for p in paths:
        p.unlink(missing_ok=True)


def classify_upload(upload: SavedUpload) -> UploadKind:
    """``zip`` (an episode archive) or ``npz``, from the file name, then the declared content type."""
    name = upload.filename.lower()
    if name.endswith(".npz"):
        kind: UploadKind | None = "npz"
    elif name.endswith(".zip"):
        kind = "zip"
    elif upload.content_type in _NPZ_TYPES:
        kind = "npz"
    elif upload.content_type in _ZIP_TYPES or (upload.content_type in _GENERIC_TYPES and "." not in name):
        kind = "zip"
    else:
        kind = None
    if kind is None:
        raise UnsupportedMediaType(
            f"unsupported upload {upload.filename!r} ({upload.content_type or 'no content type'}): "
            "expected a .zip archive of an episode or an .npz file"
        )
    return kind


def _safe_member(name: str) -> PurePosixPath | None:
    """The relative path of an archive member, or None for junk; raises BadUpload for unsafe names."""
    if "\x00" in name or "\\" in name:
        raise BadUpload(f"unsafe entry name {name!r} in the archive (backslash or NUL)")
    p = PurePosixPath(name)
    if p.is_absolute() or (p.parts and (":" in p.parts[0])):
        raise BadUpload(f"unsafe entry {name!r} in the archive: absolute path")
    if ".." in p.parts:
        raise BadUpload(f"unsafe entry {name!r} in the archive: '..' escapes the extraction directory")
    parts = [q for q in p.parts if q not in ("", ".")]
    if not parts or any(q in _JUNK or q.startswith("._") for q in parts):
        return None
    return PurePosixPath(*parts)


def check_zip(path: Path, *, settings: Settings, label: str) -> zipfile.ZipFile:
    """Open ``path`` and check entry names, types, count, total size and ratios before reading any data."""
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise BadUpload(f"{label}: not a readable zip archive ({exc})") from None
    try:
        infos = zf.infolist()
        if len(infos) > settings.max_zip_entries:
            raise BadUpload(f"{label}: {len(infos)} entries, more than the limit of {settings.max_zip_entries}")
        total = sum(i.file_size for i in infos)
        if total > settings.max_unzipped_bytes:
            raise BadUpload(
                f"{label}: expands to {total} bytes, more than the limit of {settings.max_unzipped_bytes} bytes"
            )
        for i in infos:
            _safe_member(i.filename)
            mode = (i.external_attr >> 16) & 0o170000
            if mode == stat.S_IFLNK:
                raise BadUpload(f"{label}: entry {i.filename!r} is a symbolic link; links are not accepted")
            if i.file_size > _CHUNK and i.file_size > settings.max_zip_ratio * max(i.compress_size, 1):
                raise BadUpload(
                    f"{label}: entry {i.filename!r} expands {i.file_size / max(i.compress_size, 1):.0f}x, "
                    f"more than the limit of {settings.max_zip_ratio:.0f}x (zip bomb?)"
                )
    except BaseException:
        zf.close()
        raise
    return zf


def safe_extract(path: Path, dest: Path, *, settings: Settings, label: str) -> None:
    """Extract the checked archive into ``dest``, counting real bytes (headers may lie)."""
    dest = dest.resolve()
    with check_zip(path, settings=settings, label=label) as zf:
        total = 0
        for info in zf.infolist():
            rel = _safe_member(info.filename)
            if rel is None or info.is_dir():
                continue
            target = (dest / rel).resolve()
            if dest not in target.parents:
                raise BadUpload(f"{label}: unsafe entry {info.filename!r} escapes the extraction directory")
            target.parent.mkdir(parents=True, exist_ok=True)
            written = 0
            try:
                with zf.open(info) as src, open(target, "wb") as out:
                    while chunk := src.read(_CHUNK):
                        written += len(chunk)
                        total += len(chunk)
                        if written > info.file_size or total > settings.max_unzipped_bytes:
                            raise BadUpload(f"{label}: entry {info.filename!r} is larger than its header says")
                        out.write(chunk)
            except (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, RuntimeError) as exc:
                raise BadUpload(f"{label}: entry {info.filename!r} is damaged ({exc})") from None


def episode_root(extracted: Path) -> Path:
    """Descend through single wrapper directories (``episode.zip`` -> ``episode/…``)."""
    root = extracted
    for _ in range(8):
        children = [c for c in root.iterdir() if c.name not in _JUNK]
        if len(children) == 1 and children[0].is_dir():
            root = children[0]
        else:
            break
    return root


def make_workdir(settings: Settings) -> Path:
    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix="import-", dir=settings.tmp_dir))


def remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)
