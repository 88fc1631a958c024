"""The catalogue of node types, discovered through the ``nodegraph.nodes`` entry-point group.

A distribution declares ``[project.entry-points."nodegraph.nodes"] name = "package"``. The engine imports
``package``; if it has a ``NODE_MODULES`` list, each module named there is imported too; every
:class:`~nodegraph.node.Node` subclass with a non-empty ``type_id`` found in those modules is registered.
The engine never imports a node library by name. Tests may ``register`` classes directly.
"""
from __future__ import annotations

import difflib
import importlib
import inspect
import os
import warnings
from importlib.metadata import entry_points

from .errors import UserError
from .node import Node

GROUP = "nodegraph.nodes"
#: extra node modules to load besides the entry points, comma-separated (development, tests)
EXTRA_ENV = "NODEGRAPH_MODULES"


class Registry:
    def __init__(self, discover: bool = True):
        self._types: dict[str, type[Node]] = {}
        self._discover = discover
        self._discovered = False
        self.modules: list[str] = []  # every module imported (discovered or loaded explicitly)
        self.explicit_modules: list[str] = []  # modules loaded with load_module() by the user (workers redo these)
        self._loading_discovered = False
        self._nested = 0
        self.load_errors: list[str] = []

    # -- discovery --------------------------------------------------------------------------
    def _ensure(self) -> None:
        if self._discover and not self._discovered:
            self._discovered = True
            self._loading_discovered = True
            try:
                self._discover_all()
            finally:
                self._loading_discovered = False

    def _discover_all(self) -> None:
        for ep in entry_points(group=GROUP):
            try:
                self.load_module(ep.value.split(":")[0])
            except Exception as e:  # a broken plugin must not hide the others
                msg = f"node plugin {ep.name!r} ({ep.value}) failed to load: {type(e).__name__}: {e}"
                self.load_errors.append(msg)
                warnings.warn(msg, stacklevel=2)
        for name in filter(None, (m.strip() for m in os.environ.get(EXTRA_ENV, "").split(","))):
            try:
                self.load_module(name)
            except Exception as e:
                msg = f"node module {name!r} (from ${EXTRA_ENV}) failed to import: {type(e).__name__}: {e}"
                self.load_errors.append(msg)
                warnings.warn(msg, stacklevel=2)

    def load_module(self, name: str) -> None:
        """Import ``name`` and register its Node subclasses, then those of its ``NODE_MODULES``."""
        if not self._loading_discovered and name not in self.explicit_modules and not self._nested:
            self.explicit_modules.append(name)
        mod = importlib.import_module(name)
        self._register_from(mod)
        if name not in self.modules:
            self.modules.append(name)
        for sub in getattr(mod, "NODE_MODULES", []) or []:
            if sub == name:
                continue
            try:
                self._nested += 1
                try:
                    self.load_module(sub)
                finally:
                    self._nested -= 1
            except Exception as e:
                msg = f"node module {sub!r} failed to import: {type(e).__name__}: {e}"
                self.load_errors.append(msg)
                warnings.warn(msg, stacklevel=2)

    def _register_from(self, mod) -> None:
        for obj in vars(mod).values():
            if inspect.isclass(obj) and issubclass(obj, Node) and obj is not Node and obj.type_id \
                    and obj.__module__ == mod.__name__:
                self.register(obj)

    # -- access -----------------------------------------------------------------------------
    def register(self, cls: type[Node]) -> type[Node]:
        if not (inspect.isclass(cls) and issubclass(cls, Node) and cls.type_id):
            raise TypeError(f"{cls!r} is not a Node subclass with a type_id")
        old = self._types.get(cls.type_id)
        if old is not None and old is not cls and \
                f"{old.__module__}.{old.__qualname__}" != f"{cls.__module__}.{cls.__qualname__}":
            warnings.warn(f"node type {cls.type_id!r} registered twice ({old.__module__} and {cls.__module__}); "
                          "the later one wins", stacklevel=2)
        self._types[cls.type_id] = cls
        return cls

    def __contains__(self, type_id: str) -> bool:
        self._ensure()
        return type_id in self._types

    def get(self, type_id: str) -> type[Node] | None:
        self._ensure()
        return self._types.get(type_id)

    def require(self, type_id: str) -> type[Node]:
        cls = self.get(type_id)
        if cls is None:
            raise UserError(f"unknown node type {type_id!r}", hint=self.suggest(type_id))
        return cls

    def suggest(self, type_id: str) -> str | None:
        self._ensure()
        close = difflib.get_close_matches(type_id, list(self._types), n=1, cutoff=0.5)
        hint = f"did you mean {close[0]!r}?" if close else "run `nodegraph nodes` to list the catalogue"
        if self.load_errors:
            hint += "; note: " + "; ".join(self.load_errors)
        return hint

    def types(self) -> dict[str, type[Node]]:
        self._ensure()
        return dict(sorted(self._types.items()))


_default: Registry | None = None


def default_registry() -> Registry:
    global _default
    if _default is None:
        _default = Registry()
    return _default


def register(cls: type[Node]) -> type[Node]:
    """Register a node class in the default registry (usable as a class decorator)."""
    return default_registry().register(cls)
