"""``ditto storage gc``: sweep the blob store for orphans (blobs no row references, leftover temp files) that an
import or any other writer killed mid-way left behind (:func:`storage.gc.sweep_orphans`)."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "storage_gc", "parse_age"]

_AGE_RE = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*([smhd]?)\s*$")
_UNIT_S = {"": 1.0, "s": 1.0, "m": 60.0, "h": 3600.0, "d": 86400.0}

GC_HELP = """\
Delete the blobs that no database row references and the leftover temp files of the blob store
(<data-dir>/blobs/.tmp), each only when it was last written more than --older-than ago: what an
import or any other writer killed mid-way leaves behind. A write in progress stores its blobs before
its rows and touches blobs it stores again, so the age guard keeps it; the default 1h is well above
any import. Prints every file removed (with --dry-run: every file it would remove) and the bytes
freed. Exit status 2 with a message when the data directory, the blob store or the database is
missing or unreachable (a wrong database would make every blob look orphaned: nothing is deleted
then). The store and database are those of `ditto serve` (--data-dir / DITTO_DATA_DIR,
--database-url / DITTO_DATABASE_URL)."""


def parse_age(text: str) -> float:
    """Seconds of an age such as ``90``, ``90s``, ``30m``, ``1h``, ``2d`` (argparse type)."""
    m = _AGE_RE.match(text)
    if m is None:
        raise argparse.ArgumentTypeError(f"not an age: {text!r} (e.g. 3600, 90s, 30m, 1h, 2d)")
    return float(m.group(1)) * _UNIT_S[m.group(2)]


def _size(n: int) -> str:
    for unit, f in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= f:
            return f"{n / f:.1f} {unit}"
    return f"{n} B"


def _age(s: float) -> str:
    for unit, f in (("d", 86400), ("h", 3600), ("m", 60)):
        if s >= f and s % f == 0:
            return f"{int(s // f)}{unit}"
    return f"{s:g}s"


def register(sub: Any) -> None:
    p = sub.add_parser("storage", help="maintenance of the blob store and database of `ditto serve`")
    actions = p.add_subparsers(dest="storage_command", metavar="ACTION")
    actions.required = True
    g = actions.add_parser(
        "gc",
        help="delete orphaned blobs and leftover temp files older than --older-than",
        description=GC_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    g.add_argument("--data-dir", type=Path, default=None, help="data directory (default ./ditto-data, DITTO_DATA_DIR)")
    g.add_argument(
        "--database-url",
        default=None,
        help="SQLAlchemy URL (default sqlite:///<data-dir>/ditto.db, DITTO_DATABASE_URL)",
    )
    g.add_argument(
        "--older-than",
        type=parse_age,
        default=3600.0,
        metavar="AGE",
        help="only files last written longer ago than this: seconds, or 90s, 30m, 1h, 2d (default 1h)",
    )
    g.add_argument("--dry-run", action="store_true", help="list what would be removed, delete nothing")
    g.set_defaults(func=storage_gc)


def storage_gc(args: argparse.Namespace) -> int:
    from server.settings import get_settings
    from storage.gc import StoreUnavailable, open_store, sweep_orphans

    settings = get_settings(data_dir=args.data_dir, database_url=args.database_url)
    try:
        if not settings.data_dir.is_dir():
            raise StoreUnavailable(f"no data directory at {settings.data_dir}")
        db, blobs = open_store(settings.blob_dir, settings.resolved_database_url)
    except StoreUnavailable as exc:
        print(f"ditto storage gc: error: {exc}", file=sys.stderr)
        return 2
    try:
        res = sweep_orphans(db, blobs, older_than_s=args.older_than, dry_run=args.dry_run)
    finally:
        db.dispose()
    verb = "would remove" if res.dry_run else "removed"
    for r in res.removed:
        print(f"{verb} {r.kind} {r.path} ({r.size} bytes)")
    n_blobs = sum(r.kind == "blob" for r in res.removed)
    n_tmp = len(res.removed) - n_blobs
    freed = "would free" if res.dry_run else "freed"
    print(
        f"{verb} {n_blobs} orphaned blob(s) and {n_tmp} temp file(s), {freed} {_size(res.bytes_freed)} "
        f"({res.bytes_freed} bytes); kept {res.fresh} file(s) written within {_age(res.older_than_s)} and "
        f"{res.referenced} older blob(s) that rows reference (of {res.scanned} blobs)"
    )
    return 0
