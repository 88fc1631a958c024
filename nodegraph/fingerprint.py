"""Fingerprints that enter every cache key besides a node's type, version, parameters and inputs.

* :func:`code_fingerprint`: the code that computes a node. The module defining the node class and,
  transitively, every module of the same top-level package it imports (``import``/``from ... import``
  statements anywhere in the file, also inside functions; relative imports resolved), each as its
  *normalized* compiled code: the bytecode, names and constants of every function and class body, without
  file names, line/column tables and the text of docstrings (hashed from a deterministic text, not from
  ``marshal``, whose bytes depend on reference counts). Reformatting, a comment, a docstring or moved lines
  leave the fingerprint alone; any change of code changes it (as does another Python version's compiler), so
  an edited node (or a numeric function it calls) never serves an old result, bumped ``version`` or not.
  Computed from the files on disk: a module is parsed once per process and file version (a few ms), a
  class's fingerprint is kept for the life of the class object (a reloaded module gives new classes,
  fingerprinted afresh).
* :func:`environment_fingerprint`: facts about the machine that change results, registered by the node
  library with :func:`register_environment` (e.g. which sparse factorization backend is importable). A
  registration may name the modules it concerns (``used_by``); it then enters the keys only of the nodes
  whose code (as above) includes one of them. Each callable runs once per process.

Neither imports anything new: sources are read from the module files (``importlib.util.find_spec``).
"""
from __future__ import annotations

import dis
import hashlib
import importlib.util
import inspect
import os
import re
import sys
import threading
from collections.abc import Callable
from types import CodeType
from typing import Any

__all__ = ["code_fingerprint", "code_modules", "environment_fingerprint", "register_environment"]

_lock = threading.RLock()
_MODULES: dict[str, tuple[Any, str | None, tuple[str, ...]]] = {}  # module -> (file stat, AST hash, imports)
_CLASSES: dict[type, tuple[str, tuple[str, ...]]] = {}
_ENV: dict[str, tuple[Callable[[], Any], tuple[str, ...] | None]] = {}
_ENV_VALUES: dict[str, str] = {}


def _path_of(name: str) -> tuple[str | None, bool]:
    """(path of the .py file, is_package) of module ``name``, without importing it."""
    mod = sys.modules.get(name)
    path = getattr(mod, "__file__", None) if mod is not None else None
    is_pkg = hasattr(mod, "__path__") if mod is not None else False
    if path is None:
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError, AttributeError):
            spec = None
        if spec is None or not spec.origin or not spec.has_location:
            return None, False
        path, is_pkg = spec.origin, spec.submodule_search_locations is not None
    return (str(path) if str(path).endswith(".py") else None), is_pkg


def _const_text(c: Any) -> str:
    """A deterministic text of a code constant (marshal's bytes depend on reference counts, and a frozenset's
    order on the string hash seed, so neither can be hashed directly)."""
    if isinstance(c, CodeType):
        return "code:" + _code_text(c)
    if isinstance(c, tuple):
        return "(" + ",".join(_const_text(x) for x in c) + ")"
    if isinstance(c, frozenset):
        return "frozenset(" + ",".join(sorted(_const_text(x) for x in c)) + ")"
    return f"{type(c).__name__}:{c!r}"


_CODE_ATTRS = ("co_argcount", "co_posonlyargcount", "co_kwonlyargcount", "co_flags", "co_name", "co_names",
               "co_varnames", "co_freevars", "co_cellvars")


_LOAD_CONST, _STORE_NAME = dis.opmap["LOAD_CONST"], dis.opmap["STORE_NAME"]


def _docstring_consts(code: CodeType) -> set[int]:
    """Indices in ``co_consts`` of docstrings: a function's is ``co_consts[0]`` when it is a str; a module's
    or class body's is the constant stored into ``__doc__`` (LOAD_CONST k; STORE_NAME __doc__)."""
    out = set()
    if code.co_flags & inspect.CO_NEWLOCALS and code.co_consts and isinstance(code.co_consts[0], str):
        out.add(0)  # a function
    if "__doc__" in code.co_names:
        k = code.co_names.index("__doc__")
        b = code.co_code
        for i in range(2, len(b) - 1, 2):
            if b[i] == _STORE_NAME and b[i + 1] == k and b[i - 2] == _LOAD_CONST:
                out.add(b[i - 1])
    return out


def _code_text(code: CodeType) -> str:
    """Bytecode, names and constants of ``code`` and its nested code objects, without file name, line/column
    tables and the text of docstrings (an added or removed docstring still counts)."""
    parts = [code.co_code.hex(), getattr(code, "co_exceptiontable", b"").hex()]
    parts += [repr(getattr(code, a, None)) for a in _CODE_ATTRS]
    docs = _docstring_consts(code)
    parts.append(_const_text(tuple("<doc>" if i in docs else c for i, c in enumerate(code.co_consts))))
    return "|".join(parts)


def _is_module(name: str) -> bool:
    if name in sys.modules:
        return True
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError, AttributeError):
        return False


_IMPORT = re.compile(r"^[ \t]*(?:from[ \t]+(\.*[\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n#;]*)"
                     r"|import[ \t]+([^\n#;]*))", re.M)


def _imports(src: str, name: str, is_pkg: bool, top: str) -> tuple[str, ...]:
    """Modules of package ``top`` named by the import statements of ``src`` (anywhere in the file)."""
    package = name if is_pkg else name.rpartition(".")[0]
    out: list[str] = []
    for m in _IMPORT.finditer(src):
        if m.group(3) is not None:
            out.extend(part.split()[0] for part in m.group(3).split(",") if part.split())
            continue
        rel = m.group(1)
        try:
            base = importlib.util.resolve_name(rel, package) if rel.startswith(".") else rel
        except (ImportError, ValueError):
            continue
        if not (base == top or base.startswith(top + ".")):
            continue
        out.append(base)
        for part in m.group(2).strip("()").replace("\\", " ").split(","):
            words = part.split()
            if words and words[0] != "*" and _is_module(f"{base}.{words[0]}"):
                out.append(f"{base}.{words[0]}")
    mods = []
    for mod in out:
        if mod == top or mod.startswith(top + "."):
            parts = mod.split(".")  # "import a.b.c" also runs a and a.b
            mods.extend(".".join(parts[:k]) for k in range(1, len(parts) + 1))
    return tuple(dict.fromkeys(m for m in mods if m != name))


def _module(name: str, top: str) -> tuple[str | None, tuple[str, ...]]:
    """(normalized-AST hash, project imports) of a module; recomputed only when its file changes."""
    path, is_pkg = _path_of(name)
    src = None
    sig = None
    if path is not None:
        try:
            st = os.stat(path)
            sig = (path, st.st_mtime_ns, st.st_size)
        except OSError:
            path = None
    with _lock:
        got = _MODULES.get(name)
        if got is not None and got[0] == sig:
            return got[1], got[2]
    if path is not None:
        try:
            with open(path, "rb") as f:
                src = f.read().decode("utf-8", "replace")
        except OSError:
            src = None
    if src is None:
        result: tuple[str | None, tuple[str, ...]] = (None, ())
    else:
        imports = _imports(src, name, is_pkg, top)
        try:
            code = compile(src, "<fingerprint>", "exec", dont_inherit=True)
            blob = _code_text(code).encode("utf-8", "backslashreplace")
        except (SyntaxError, ValueError):
            blob = src.encode("utf-8", "replace")
        result = (hashlib.sha256(blob).hexdigest(), imports)
    with _lock:
        _MODULES[name] = (sig, *result)
    return result


def code_modules(cls: type) -> dict[str, str | None]:
    """Module name -> normalized-AST hash of the code computing ``cls`` (its module and the modules of the
    same top-level package it imports, transitively). None for a module without a source file."""
    root = cls.__module__
    top = root.split(".")[0]
    seen: dict[str, str | None] = {}
    stack = [root]
    while stack:
        name = stack.pop()
        if name in seen:
            continue
        h, imports = _module(name, top)
        seen[name] = h
        stack.extend(m for m in imports if m not in seen)
    return dict(sorted(seen.items()))


def code_fingerprint(cls: type) -> str:
    """SHA-256 (hex) over :func:`code_modules` of ``cls`` and the class's qualified name; cached per class.

    A class without source file (defined in ``__main__`` of ``python -c``, say) is fingerprinted by its
    module and qualified name only."""
    with _lock:
        got = _CLASSES.get(cls)
    if got is not None:
        return got[0]
    mods = code_modules(cls)
    h = hashlib.sha256(b"nodegraph-code-v1\0")
    h.update(f"{cls.__module__}:{cls.__qualname__}\0".encode())
    for name, mh in mods.items():
        h.update(f"{name}={mh}\0".encode())
    fp = h.hexdigest()
    with _lock:
        _CLASSES[cls] = (fp, tuple(mods))
    return fp


def register_environment(name: str, fn: Callable[[], Any], used_by: tuple[str, ...] | list[str] | None = None) -> None:
    """Make ``str(fn())`` part of the cache key of nodes. ``used_by``: module names; the fingerprint then
    enters only the keys of nodes whose code (:func:`code_modules`) includes one of them (default: all
    nodes). ``fn`` runs once per process, when a key first needs it."""
    with _lock:
        _ENV[name] = (fn, tuple(used_by) if used_by is not None else None)
        _ENV_VALUES.pop(name, None)


def _env_value(name: str) -> str:
    with _lock:
        if name in _ENV_VALUES:
            return _ENV_VALUES[name]
        fn = _ENV[name][0]
    try:
        v = str(fn())
    except Exception as e:  # a broken probe must not break runs; its failure is itself a fingerprint
        v = f"error: {type(e).__name__}: {e}"
    with _lock:
        _ENV_VALUES[name] = v
    return v


def environment_fingerprint(cls: type | None = None) -> dict[str, str]:
    """The registered environment fingerprints that concern ``cls`` (all of them for None), by name."""
    with _lock:
        regs = dict(_ENV)
    if cls is not None:
        code_fingerprint(cls)
        with _lock:
            mods = set(_CLASSES[cls][1])
    else:
        mods = None
    out = {}
    for name, (_, used_by) in sorted(regs.items()):
        if used_by is None or mods is None or mods.intersection(used_by):
            out[name] = _env_value(name)
    return out


def clear_caches() -> None:
    """Forget the per-process fingerprints (tests that edit a module's file)."""
    with _lock:
        _MODULES.clear()
        _CLASSES.clear()
        _ENV_VALUES.clear()
