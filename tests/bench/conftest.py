"""A tiny DITTO-Sim benchmark (one task, two demonstrations, 320x240), rendered once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from ditto_core.bench import make_benchmark


@pytest.fixture(scope="session")
def tiny_bench(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bench")
    make_benchmark(root, ["coke_tray"], demos=2, seed=0, resolution=(320, 240), show_bar=False)
    return root
