"""Every name a package exports through ``__all__`` resolves."""

import importlib

import pytest

PACKAGES = [
    "ditto_core",
    "ditto_core.camera",
    "ditto_core.errors",
    "ditto_core.recording",
    "ditto_core.documents",
    "ditto_core.correspondence.base",
    "ditto_core.io",
    "ditto_core.rigid",
    "ditto_core.mixing",
    "ditto_core.trajectory",
    "ditto_core.warp",
    "ditto_core.synthetic",
    "ditto_core.cli_pipeline",
]


@pytest.mark.parametrize("name", PACKAGES)
def test_all_names_resolve(name: str) -> None:
    mod = importlib.import_module(name)
    for attr in getattr(mod, "__all__", []):
        assert hasattr(mod, attr), f"{name}.__all__ lists {attr!r} which does not exist"
