"""Fixtures for the server tests: each test gets its own data dir and SQLite database."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from server_testlib import Episodes, upload

from server.main import create_app
from server.settings import Settings


@pytest.fixture
def episodes(tmp_path: Path) -> Episodes:
    root = tmp_path / "episodes"
    root.mkdir()
    return Episodes(root)


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(
        data_dir=tmp_path / "data",
        sample_demo=False,
        viewer=False,
        workers=1,
        blob_fsync=False,
        max_upload_bytes=20 * 1024 * 1024,
        cancel_grace_s=1.0,
    )


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as c:
        yield c


@pytest.fixture
def demo(client: TestClient, episodes: Episodes) -> dict:
    """One uploaded demo (our mask layout) as the API answered it."""
    r = upload(client, "ours.zip", episodes.zip(episodes.ours()))
    assert r.status_code == 201, r.text
    return r.json()
