"""Application settings (pydantic-settings, environment prefix ``DITTO_``).

Created in one place -- :func:`get_settings` at the edge (CLI, worker) -- and passed down; nothing
reads the environment at import time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "get_settings"]


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="DITTO_", extra="ignore")

    data_dir: Path = Field(default=Path("ditto-data"), description="blobs, the SQLite database, run outputs")
    database_url: str | None = Field(
        default=None, description="any SQLAlchemy URL; default sqlite:///<data_dir>/ditto.db"
    )
    host: str = "127.0.0.1"
    port: int = 8000
    api_token: str | None = Field(
        default=None, description="when set, every API call but /healthz needs this bearer token"
    )
    cors_origins: list[str] = Field(default_factory=list, description="CORS is off unless origins are listed")

    # Uploads
    max_upload_bytes: int = Field(default=2 * 1024**3, description="largest accepted upload body")
    max_zip_entries: int = 100_000
    max_unzipped_bytes: int = Field(default=8 * 1024**3, description="total uncompressed size of an archive")
    # Deflate cannot exceed ~1030:1, so 1000 refuses only degenerate entries (or bzip2/lzma bombs); the
    # total size above is the real bound.
    max_zip_ratio: float = Field(
        default=1000.0, description="largest uncompressed/compressed ratio of an entry > 1 MiB"
    )
    max_mask_bytes: int = 16 * 1024**2
    thumbnail_width: int = 160
    import_threads: int = Field(default=2, ge=1, description="threads that encode frames of an upload")

    # Jobs
    job_backend: Literal["pool", "celery"] = "pool"
    workers: int = Field(default=2, ge=1, description="processes of the embedded pool")
    celery_broker_url: str = "redis://127.0.0.1:6379/0"
    celery_queue: str = "ditto"
    cancel_grace_s: float = Field(
        default=3.0, description="a running job that ignores cancellation is killed after this"
    )
    requeue_on_restart: bool = Field(default=True, description="re-queue (once) jobs found running at start-up")

    # Extras
    sample_demo: bool = Field(default=True, description="render and import the sample demonstration on first start")
    sample_resolution: tuple[int, int] = Field(default=(320, 240), description="(width, height) of the sample")
    webui_dir: Path | None = Field(default=None, description="static web UI; default: webui/ next to the packages")
    viewer: bool = True
    viewer_port: int = 8081
    blob_fsync: bool = True
    access_log: bool = Field(default=False, description="log every request (costs ~10% throughput)")
    hot_path: bool = Field(
        default=True, description="answer GET /demos/{id} and thumbnails before FastAPI's routing (same answers)"
    )
    response_cache_bytes: int = Field(
        default=64 * 1024**2, ge=0, description="in-process cache of demo JSON and thumbnails (0: off)"
    )

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'ditto.db').resolve()}"

    @property
    def blob_dir(self) -> Path:
        return self.data_dir / "blobs"

    @property
    def tmp_dir(self) -> Path:
        return self.data_dir / "tmp"


def get_settings(**overrides: object) -> Settings:
    """Settings from the environment, with explicit overrides (CLI flags) on top."""
    return Settings(**{k: v for k, v in overrides.items() if v is not None})  # type: ignore[arg-type]
