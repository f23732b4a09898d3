"""``ditto serve`` (API + web UI + viewer) and ``ditto worker`` (a Celery worker)."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
from pathlib import Path
from typing import Any

__all__ = ["register", "serve", "worker"]

log = logging.getLogger("ditto.serve")


def register(sub: Any) -> None:
    p = sub.add_parser("serve", help="start the API, the web UI and the 3D viewer")
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1, DITTO_HOST)")
    p.add_argument("--port", type=int, default=None, help="port (default 8000, DITTO_PORT)")
    p.add_argument("--data-dir", type=Path, default=None, help="data directory (default ./ditto-data, DITTO_DATA_DIR)")
    p.add_argument("--no-viewer", action="store_true", help="do not start the viser viewer")
    p.add_argument("--no-sample", action="store_true", help="do not create the sample demonstration")
    p.set_defaults(func=serve)

    w = sub.add_parser("worker", help="run a Celery job worker (DITTO_JOB_BACKEND=celery)")
    w.add_argument("--data-dir", type=Path, default=None, help="shared data directory (DITTO_DATA_DIR)")
    w.add_argument("--concurrency", type=int, default=1, help="jobs at once in this worker")
    w.add_argument("--name", default=None, help="celery node name (default ditto@%%h-<pid>)")
    w.add_argument("--loglevel", default="INFO")
    w.set_defaults(func=worker)


def _start_viewer(settings: Any) -> str | None:
    if not settings.viewer or importlib.util.find_spec("server.viewer") is None:
        return None
    try:
        mod = importlib.import_module("server.viewer")
        handle = mod.start_viewer(settings=settings, host=settings.host, port=settings.viewer_port)
    except Exception:
        log.exception("the 3D viewer could not be started; continuing without it")
        return None
    url = getattr(handle, "url", None) or f"http://{settings.host}:{settings.viewer_port}"
    log.info("3D viewer: %s", url)
    return str(url)


def serve(args: argparse.Namespace) -> int:
    import uvicorn

    from server.main import create_app
    from server.settings import get_settings

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("alembic").setLevel(logging.WARNING)
    settings = get_settings(host=args.host, port=args.port, data_dir=args.data_dir)
    if args.no_viewer:
        settings.viewer = False
    if args.no_sample:
        settings.sample_demo = False
    app = create_app(settings)
    app.state.ditto.viewer_url = _start_viewer(settings)
    log.info("DITTO Studio on http://%s:%s (data: %s)", settings.host, settings.port, settings.data_dir.resolve())
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info", access_log=settings.access_log)
    return 0


def worker(args: argparse.Namespace) -> int:
    import os

    from server.jobs.celery_backend import make_celery
    from server.settings import get_settings

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    settings = get_settings(data_dir=args.data_dir)
    app = make_celery(settings)
    name = args.name or f"ditto@%h-{os.getpid()}"
    pool = "solo" if args.concurrency <= 1 else "prefork"
    argv = [
        "worker",
        f"--loglevel={args.loglevel}",
        f"--pool={pool}",
        f"--concurrency={args.concurrency}",
        "-n",
        name,
        "-Q",
        settings.celery_queue,
    ]
    app.worker_main(argv)
    return 0
