"""Another checkout's ``ditto_core`` modules loaded beside this tree's, for same-process A/B timings.

:class:`CheckoutFinder` serves a chosen set of ``ditto_core`` module names from another checkout's files
(:mod:`ditto_core.bench.warp_timing` binds a baseline warp with it); :class:`Checkout` keeps such a set of
modules apart from this process's and puts it in place only inside :meth:`Checkout.active`, so that the
baseline's lazy imports (``from ditto_core.x import y`` inside a function body) resolve to the baseline's
modules at call time too, while the modules outside the set (recordings, I/O, errors) are shared.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["CheckoutFinder", "Checkout"]


class CheckoutFinder(importlib.abc.MetaPathFinder):
    """Finds the modules named by ``swapped(name)`` under ``root`` (a checkout: ``root/ditto_core/...``),
    packages (``__init__.py``) included; other names are left to the usual finders."""

    def __init__(self, root: str | Path, swapped: Callable[[str], bool]) -> None:
        self.root = Path(root)
        self.swapped = swapped

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if not self.swapped(name):
            return None
        base = self.root.joinpath(*name.split("."))
        if (base / "__init__.py").is_file():
            return importlib.util.spec_from_file_location(
                name, base / "__init__.py", submodule_search_locations=[str(base)]
            )
        f = base.with_suffix(".py")
        if not f.is_file():
            return None
        return importlib.machinery.ModuleSpec(name, importlib.machinery.SourceFileLoader(name, str(f)), origin=str(f))


def _bind(modules: dict[str, ModuleType], drop: Sequence[str] = ()) -> None:
    """Point each module's parent package attribute at it (``ditto_core.tracking`` -> the given module), and
    remove the attributes of ``drop`` (modules that no longer exist on this side)."""
    for name in drop:
        parent, _, child = name.rpartition(".")
        p = sys.modules.get(parent)
        if p is not None and child in vars(p):
            delattr(p, child)
    for name, mod in modules.items():
        parent, _, child = name.rpartition(".")
        p = sys.modules.get(parent)
        if p is not None:
            setattr(p, child, mod)


class Checkout:
    """The modules ``prefixes`` (e.g. ``"ditto_core.tracking"``, and everything below each) of the checkout at
    ``root``, loaded on demand inside :meth:`active` and kept apart from this process's modules outside it."""

    def __init__(self, root: str | Path, prefixes: Sequence[str]) -> None:
        self.root = Path(root)
        if not (self.root / "ditto_core" / "__init__.py").is_file():
            raise FileNotFoundError(f"{self.root / 'ditto_core'} not found: a baseline is a checkout of this repo")
        self.prefixes = tuple(prefixes)
        self._modules: dict[str, ModuleType] = {}

    def swapped(self, name: str) -> bool:
        return any(name == p or name.startswith(p + ".") for p in self.prefixes)

    @contextlib.contextmanager
    def active(self) -> Iterator[None]:
        """This process's swapped modules set aside and the checkout's in their place (imports inside load
        the checkout's files); everything is back as it was after, the checkout's modules kept for next time."""
        own = {n: m for n, m in sys.modules.items() if self.swapped(n)}
        for n in own:
            del sys.modules[n]
        sys.modules.update(self._modules)
        _bind(self._modules)
        finder = CheckoutFinder(self.root, self.swapped)
        sys.meta_path.insert(0, finder)
        try:
            yield
        finally:
            sys.meta_path.remove(finder)
            self._modules = {n: m for n, m in sys.modules.items() if self.swapped(n)}
            for n in self._modules:
                del sys.modules[n]
            sys.modules.update(own)
            _bind(own, drop=[n for n in self._modules if n not in own])

    def import_module(self, name: str) -> ModuleType:
        """The checkout's module ``name`` (one of the swapped ones)."""
        with self.active():
            return importlib.import_module(name)
