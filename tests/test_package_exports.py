"""Every name a module exports through ``__all__`` resolves, in every package of the project."""

import importlib
import pkgutil

import pytest

ROOTS = ["ditto_core", "storage", "server"]
# alembic's env.py runs migrations on import; it is not a library module.
EXCLUDE_PREFIXES = ("storage.migrations",)


def _modules() -> list[str]:
    names = []
    for root in ROOTS:
        pkg = importlib.import_module(root)
        names.append(root)
        for info in pkgutil.walk_packages(pkg.__path__, prefix=f"{root}."):
            if not info.name.startswith(EXCLUDE_PREFIXES) and not info.name.endswith("__main__"):
                names.append(info.name)
    return names


MODULES = _modules()


def test_discovers_the_packages() -> None:
    for expected in ("ditto_core.correspondence", "ditto_core.scenes", "ditto_core.bench", "ditto_core.segment",
                     "ditto_core.robot", "ditto_core.sim", "storage.models", "server.main"):  # fmt: skip
        assert expected in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_all_names_resolve(name: str) -> None:
    mod = importlib.import_module(name)
    for attr in getattr(mod, "__all__", []):
        assert hasattr(mod, attr), f"{name}.__all__ lists {attr!r} which does not exist"
