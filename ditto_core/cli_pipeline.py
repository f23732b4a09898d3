"""``ditto extract``, ``ditto warp`` and ``ditto extract-bench``: the core pipeline on the command line.

    ditto extract EPISODE_DIR -o TRAJ.json [--method dis] [--frames 11] [--bad-frames 3,7]
    ditto warp TRAJ.json LIVE_DIR -o WARPED.json [--method xfeat] [--detect] [--live-frame 0]
               [--mixing gaussian|normalized] [--demo EPISODE_DIR]
    ditto extract-bench EPISODE_DIR [--repeats 5] [--live LIVE_DIR]

Malformed input raises a typed :class:`~ditto_core.errors.DittoError`, which ``ditto`` prints as one line
and turns into exit code 2.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from pydantic import ValidationError

from ditto_core.documents import TrajDocument, WarpedDocument
from ditto_core.errors import InvalidConfig, InvalidRecording
from ditto_core.io import load_recording
from ditto_core.io._files import atomic_write_text
from ditto_core.mixing import MIXING_NAMES
from ditto_core.trajectory import ExtractConfig, extract_trajectory, extraction_method
from ditto_core.warp import WarpConfig, matcher_options, warp_trajectory

__all__ = [
    "register",
    "parse_frame_list",
    "read_traj",
    "write_document",
    "document_schemas",
    "export_schemas",
    "parse_options",
]


def parse_frame_list(text: str | None) -> list[int]:
    """``"3,7, 9-11"`` -> [3, 7, 9, 10, 11]; raises InvalidConfig on anything else."""
    if not text:
        return []
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if b < a:
                    raise ValueError
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
        except ValueError as exc:
            raise InvalidConfig(f"--bad-frames must be frame numbers like 3,7 or 9-11, got {part!r}") from exc
    if any(f < 0 for f in out):
        raise InvalidConfig(f"--bad-frames must be >= 0, got {text!r}")
    return sorted(set(out))


def parse_options(items: list[str] | None) -> dict[str, object]:
    """``["rotations=1", "preset=fast"]`` -> ``{"rotations": 1, "preset": "fast"}`` (values parsed as JSON
    when possible, else kept as strings); raises InvalidConfig on an item without ``=``."""
    out: dict[str, object] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InvalidConfig(f"options must look like KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def read_traj(path: str | Path) -> TrajDocument:
    """Read and validate a TRAJ JSON file (InvalidRecording naming the file and the problem)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise InvalidRecording(f"{p}: cannot read TRAJ file ({exc.strerror or exc})") from exc
    try:
        return TrajDocument.model_validate_json(text)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(x) for x in first.get("loc", ())) or "document"
        raise InvalidRecording(f"{p}: not a valid TRAJ document: {where}: {first.get('msg')}") from exc


def write_document(path: str | Path, doc: TrajDocument | WarpedDocument) -> Path:
    """Write a document as indented JSON, atomically."""
    p = Path(path)
    atomic_write_text(p, doc.model_dump_json(indent=2) + "\n")
    return p


def document_schemas() -> dict[str, str]:
    """File name -> JSON Schema text of the TRAJ and WARPED documents (``docs/schemas/``)."""
    return {
        "traj.schema.json": json.dumps(TrajDocument.model_json_schema(), indent=2, sort_keys=True) + "\n",
        "warped.schema.json": json.dumps(WarpedDocument.model_json_schema(), indent=2, sort_keys=True) + "\n",
    }


def export_schemas(out_dir: str | Path = "docs/schemas") -> list[Path]:
    """Write the documents' JSON Schemas: ``python -c "from ditto_core.cli_pipeline import export_schemas;
    export_schemas()"`` (tests/core/test_schemas.py checks that the committed files are current)."""
    out = []
    for name, text in document_schemas().items():
        p = Path(out_dir) / name
        atomic_write_text(p, text)
        out.append(p)
    return out


@contextmanager
def _progress_bar(enabled: bool, desc: str) -> Iterator[Callable[[float, str], None] | None]:
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    bar = tqdm(total=100, desc=desc, file=sys.stderr, leave=False, bar_format="{percentage:3.0f}%|{bar:20}| {desc}")
    state = {"n": 0}

    def update(fraction: float, stage: str) -> None:
        n = int(round(100 * min(max(fraction, 0.0), 1.0)))
        if n > state["n"]:
            bar.update(n - state["n"])
            state["n"] = n
        bar.set_description_str(f"{desc}: {stage}")

    try:
        yield update
    finally:
        bar.close()


def _extract(args: argparse.Namespace) -> int:
    cfg = ExtractConfig(frames=args.frames, method=args.method, method_options=parse_options(args.option))
    # absolute, so that `ditto warp` finds the demonstration from any working directory
    rec = load_recording(Path(args.episode).resolve())
    with _progress_bar(not args.quiet, "extract") as progress:
        doc = extract_trajectory(rec, cfg, bad_frames=parse_frame_list(args.bad_frames), progress=progress)
    write_document(args.output, doc)
    weak = [i for i, s in enumerate(doc.steps) if s.weak]
    print(
        f"wrote {args.output}: {len(doc.frames)} frames {doc.frames}, method {doc.method}, "
        f"{sum(doc.inliers)} inliers, {len(weak)} weak step(s), {doc.timings['total']:.2f} s"
    )
    for w in doc.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _warp(args: argparse.Namespace) -> int:
    traj = read_traj(args.traj)
    demo_path = args.demo or traj.episode
    if not demo_path or not Path(demo_path).exists():
        raise InvalidRecording(
            f"{args.traj}: the demonstration {demo_path!r} named in the TRAJ is not on disk; pass --demo EPISODE_DIR"
        )
    demo = load_recording(demo_path)
    live = load_recording(args.live)
    cfg = WarpConfig(
        method=args.method,
        detect=args.detect,
        mixing=args.mixing,
        registration=args.registration,
        method_options=parse_options(args.option),
    )
    with _progress_bar(not args.quiet, "warp") as progress:
        doc = warp_trajectory(traj, demo, live, cfg, live_frame=args.live_frame, progress=progress)
    write_document(args.output, doc)
    print(
        f"wrote {args.output}: {len(doc.frames)} poses, method {doc.method}, object inliers "
        f"{int(doc.object_match['inliers'])}"
        + (f", secondary inliers {int(doc.secondary_match['inliers'])}" if doc.secondary_match else "")
        + (f", transforms from {doc.match_source}" if doc.match_source else "")
        + f", {doc.timings['total']:.2f} s"
    )
    for w in doc.warnings:
        print(f"warning: {w}", file=sys.stderr)
    return 0


def _bench(args: argparse.Namespace) -> int:
    if args.repeats < 1:
        raise InvalidConfig(f"--repeats must be >= 1, got {args.repeats}")
    ecfg = ExtractConfig(frames=args.frames, method=args.method, method_options=parse_options(args.option))
    wcfg = WarpConfig(method=args.warp_method, detect=args.detect, method_options=parse_options(args.warp_option))
    ext, wrp, ext_cpu, wrp_cpu = [], [], [], []
    load_before = os.getloadavg()[0]
    stages: dict[str, list[float]] = {}
    traj = None
    from ditto_core.correspondence import get_method

    within = extraction_method(ecfg)
    between = get_method(wcfg.method if not wcfg.detect else wcfg.method + "+detect", **matcher_options(wcfg))
    for r in range(args.repeats):
        # Fresh loads each repeat: file reading and decoding count as pipeline time.
        rec = load_recording(args.episode)
        t0, c0 = time.perf_counter(), time.process_time()
        traj = extract_trajectory(rec, ecfg, matcher=within)
        ext.append(time.perf_counter() - t0)
        ext_cpu.append(time.process_time() - c0)
        demo = load_recording(args.episode)
        live = load_recording(args.live or args.episode)
        t0, c0 = time.perf_counter(), time.process_time()
        w = warp_trajectory(traj, demo, live, wcfg, matcher=between)
        wrp.append(time.perf_counter() - t0)
        wrp_cpu.append(time.process_time() - c0)
        for k, v in {
            **{f"extract.{k}": v for k, v in traj.timings.items()},
            **{f"warp.{k}": v for k, v in w.timings.items()},
        }.items():
            stages.setdefault(k, []).append(v)
        print(f"repeat {r + 1}/{args.repeats}: extraction {ext[-1]:.3f} s, warping {wrp[-1]:.3f} s", file=sys.stderr)
    assert traj is not None
    K = traj.intrinsics
    result = {
        "episode": str(args.episode),
        "live": str(args.live or args.episode),
        "resolution": f"{K.width}x{K.height}",
        "frames": len(traj.frames),
        "extract_method": ecfg.method,
        "warp_method": between.name if hasattr(between, "name") else wcfg.method,
        "repeats": args.repeats,
        "extraction_median_s": statistics.median(ext),
        "warping_median_s": statistics.median(wrp),
        # CPU seconds of this process (all threads): less sensitive to other processes on a shared machine
        "extraction_cpu_median_s": statistics.median(ext_cpu),
        "warping_cpu_median_s": statistics.median(wrp_cpu),
        "load_average_1min": [load_before, os.getloadavg()[0]],
        "cpu_count": os.cpu_count(),
        "stages_median_s": {k: statistics.median(v) for k, v in sorted(stages.items())},
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(
            f"episode {result['episode']} ({result['resolution']}, {result['frames']} frames), {args.repeats} repeats"
        )
        print(f"load average {load_before:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        print("| stage | method | median wall [s] | median CPU [s] |")
        print("|---|---|---|---|")
        for stage, method, wall, cpu in (
            ("extraction", result["extract_method"], result["extraction_median_s"], result["extraction_cpu_median_s"]),
            ("warping", result["warp_method"], result["warping_median_s"], result["warping_cpu_median_s"]),
        ):
            print(f"| {stage} | {method} | {wall:.3f} | {cpu:.3f} |")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``extract``, ``warp`` and ``extract-bench`` to the ``ditto`` command."""
    p = subparsers.add_parser(
        "extract",
        help="extract the object trajectory of a demonstration (TRAJ.json)",
        description="Extract the object trajectory of one RGB-D demonstration (paper Sec. III-A) into a TRAJ "
        "JSON document. EPISODE_DIR may be any supported layout (DITTO dataset, masks/, generic, .npz).",
    )
    p.add_argument("episode", metavar="EPISODE_DIR", help="the demonstration (directory or .npz)")
    p.add_argument("-o", "--output", required=True, metavar="TRAJ.json", help="where to write the TRAJ document")
    p.add_argument("--method", default="dis", help="correspondence method within the demo (default: dis)")
    p.add_argument(
        "-O",
        "--option",
        action="append",
        metavar="KEY=VALUE",
        help="an option of the correspondence method, e.g. -O preset=fast (repeatable)",
    )
    p.add_argument("--frames", type=int, default=11, help="number of sampled frames T (default: 11)")
    p.add_argument("--bad-frames", default="", metavar="LIST", help="frames to skip, e.g. 3,7 or 9-11")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_extract)

    p = subparsers.add_parser(
        "warp",
        help="warp a TRAJ onto a live RGB-D view (WARPED.json)",
        description="Transfer an extracted trajectory to a live observation (paper Sec. III-B). LIVE_DIR may "
        "be any supported layout; one frame suffices.",
    )
    p.add_argument("traj", metavar="TRAJ.json", help="a TRAJ document from `ditto extract`")
    p.add_argument("live", metavar="LIVE_DIR", help="the live observation (directory or .npz)")
    p.add_argument("-o", "--output", required=True, metavar="WARPED.json", help="where to write the WARPED document")
    p.add_argument("--method", default="xfeat", help="correspondence method demo -> live (default: xfeat)")
    p.add_argument(
        "-O", "--option", action="append", metavar="KEY=VALUE", help="an option of the method, e.g. -O rotations=1"
    )
    p.add_argument("--detect", action="store_true", help="re-detect the objects first (CNOS-like crops)")
    p.add_argument("--live-frame", type=int, default=0, help="which live frame to use (default: 0)")
    p.add_argument(
        "--registration",
        choices=("off", "fallback", "always"),
        default="fallback",
        help="tabletop registration when the matcher is not convincing (default: fallback; off = matcher only)",
    )
    p.add_argument(
        "--mixing",
        choices=MIXING_NAMES,
        default="normalized",
        help="trajectory blending: normalized (official code, default) or gaussian (the paper's text)",
    )
    p.add_argument("--demo", default=None, metavar="EPISODE_DIR", help="the demo, if not at the TRAJ's path")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_warp)

    p = subparsers.add_parser(
        "extract-bench",
        help="time extraction and warping (medians of repeats)",
        description="Run extraction and warping REPEATS times on one episode and report the median pipeline "
        "times (file loading included, model loading excluded).",
    )
    p.add_argument("episode", metavar="EPISODE_DIR")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--live", default=None, metavar="LIVE_DIR", help="live observation (default: the episode)")
    p.add_argument("--method", default="dis")
    p.add_argument("-O", "--option", action="append", metavar="KEY=VALUE", help="option of --method (repeatable)")
    p.add_argument("--warp-method", default="xfeat")
    p.add_argument("--warp-option", action="append", metavar="KEY=VALUE", help="option of --warp-method (repeatable)")
    p.add_argument("--detect", action="store_true")
    p.add_argument("--frames", type=int, default=11)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_bench)
