"""Every name in ``__all__`` of the storage and server modules resolves (the viewer is the UI's)."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import server
import storage

MODULES = sorted(
    {m.name for pkg in (storage, server) for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")}
    - {"storage.migrations.env"}  # alembic's script, run only by alembic
)


@pytest.mark.parametrize("name", ["storage", "server", *MODULES])
def test_all_names_resolve(name: str) -> None:
    mod = importlib.import_module(name)
    for attr in getattr(mod, "__all__", []):
        assert hasattr(mod, attr), f"{name}.__all__ lists {attr!r} which does not exist"
