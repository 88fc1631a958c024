"""Checking node parameters against their specs (type, range, choices) and applying defaults."""
from __future__ import annotations

import difflib
import math
from typing import Any

from .errors import GraphError, ValidationErrors
from .node import Node, Param


def _is_number(v: Any) -> bool:
    """A finite int or float that converts to a float (an integer of 400 digits does not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def short(v: Any, limit: int = 80) -> str:
    """``repr(v)`` cut to about ``limit`` characters (error messages never echo a 10 MB value)."""
    if isinstance(v, int) and not isinstance(v, bool) and v.bit_length() > 200:
        return f"<an integer of about {int(v.bit_length() * 0.30103) + 1} digits>"
    if isinstance(v, (list, tuple, dict, str)) and len(v) > limit:
        kind = {list: "list", tuple: "tuple", dict: "object", str: "string"}.get(type(v), type(v).__name__)
        try:
            head = repr(v[:20] if not isinstance(v, dict) else dict(list(v.items())[:5]))
        except (TypeError, ValueError, RecursionError):
            head = ""
        return head[:limit] + f"... (a {kind} of {len(v)} items)"
    try:
        r = repr(v)
    except (ValueError, RecursionError):
        return f"<a {type(v).__name__}>"
    return r if len(r) <= limit else r[:limit] + f"... ({len(r)} characters)"


def _flatten(v: Any):
    stack = [v]
    while stack:  # iterative: a deeply nested list cannot overflow the stack
        x = stack.pop()
        if isinstance(x, (list, tuple)):
            stack.extend(reversed(x))
        else:
            yield x


def _float_error(value: Any) -> str | None:
    return None if _is_number(value) else f"must be a number, got {short(value)}"


def _int_error(value: Any) -> str | None:
    if not (isinstance(value, int) and not isinstance(value, bool)):
        return f"must be an integer, got {short(value)}"
    if not _is_number(value):
        return f"must be an integer of at most 308 digits, got {short(value)}"
    return None


def _bool_error(value: Any) -> str | None:
    return None if isinstance(value, bool) else f"must be true or false, got {short(value)}"


def _str_error(value: Any) -> str | None:
    return None if isinstance(value, str) else f"must be a string, got {short(value)}"


def _array_error(value: Any) -> str | None:
    if not isinstance(value, list):
        return f"must be a list, got {short(value)}"
    for x in _flatten(value):
        if not (_is_number(x) or isinstance(x, str)):
            return f"must contain only numbers or strings, got {short(x)}"
    return None


def _number_or_array_error(value: Any) -> str | None:
    if _is_number(value) or (isinstance(value, list) and all(_is_number(x) for x in _flatten(value))):
        return None
    return f"must be a number or a list of numbers, got {short(value)}"


#: the check of a value's type, per parameter type (types not listed, such as ``json``, take any value)
_TYPE_CHECKS = {"float": _float_error, "int": _int_error, "bool": _bool_error, "str": _str_error,
                "path": _str_error, "array": _array_error, "number_or_array": _number_or_array_error}


def _range_error(spec: Param, value: Any) -> str | None:
    """The first number in ``value`` outside ``[spec.min, spec.max]``, as an error message."""
    if spec.type not in ("float", "int", "array", "number_or_array"):
        return None
    for x in _flatten(value):
        if not _is_number(x):
            continue
        if spec.min is not None and x < spec.min:
            return f"must be >= {spec.min}, got {short(x)}"
        if spec.max is not None and x > spec.max:
            return f"must be <= {spec.max}, got {short(x)}"
    return None


def _choice_error(spec: Param, value: Any) -> str | None:
    """The first item of ``value`` not among ``spec.choices`` (the strings of an array or json value, else the
    value itself), as an error message with the closest choice as a hint."""
    if spec.choices is None:
        return None
    items = [x for x in _flatten(value) if isinstance(x, str)] if spec.type in ("array", "json") else [value]
    for x in items:
        if x not in spec.choices:
            close = difflib.get_close_matches(str(x), [str(c) for c in spec.choices], n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            return f"must be one of {list(spec.choices)}, got {short(x)}{hint}"
    return None


def check_param(spec: Param, value: Any) -> str | None:
    """Return an error message, or None if ``value`` satisfies ``spec`` (type, then range, then choices)."""
    if value is None:
        return None if spec.default is None else f"must be a {spec.type}, got null"
    type_check = _TYPE_CHECKS.get(spec.type)
    return (type_check(value) if type_check else None) or _range_error(spec, value) or _choice_error(spec, value)


def resolve_path(value: str, base_dir: str) -> dict:
    """A ``path`` parameter: ``value`` relative to ``base_dir``, which it may not leave (``..``, absolute
    paths, symlinks pointing out); returns ``{"path", "file", "sha256"}``. Raises ValueError."""
    import hashlib
    import os

    if not value or os.path.isabs(value) or os.path.splitdrive(value)[0]:
        raise ValueError(f"must be a path relative to the graph file's folder, got {value!r}")
    base = os.path.realpath(base_dir)
    real = os.path.realpath(os.path.join(base, value))
    if os.path.commonpath([base, real]) != base:
        raise ValueError(f"{value!r} leads outside the graph file's folder {base} (paths with '..' or symlinks "
                         "leaving it are refused)")
    if not os.path.isfile(real):
        raise ValueError(f"file {value!r} not found in {base}")
    h = hashlib.sha256()
    with open(real, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return {"path": value, "file": real, "sha256": h.hexdigest()}


def resolve_params(node_cls: type[Node], given: dict[str, Any], node_id: str, pointer_base: str | None = None,
                   base_dir: str | None = None) -> dict:
    """Validate ``given`` against ``node_cls.params`` and fill defaults. Raises ValidationErrors.

    ``path`` parameters are resolved against ``base_dir`` (the graph file's folder; default the current
    directory) by :func:`resolve_path`, so their file digests enter the cache key."""
    base = pointer_base if pointer_base is not None else f"/nodes/{node_id}/params"
    errors: list[GraphError] = []
    out: dict[str, Any] = {}
    for name in given:
        if name not in node_cls.params:
            close = difflib.get_close_matches(name, list(node_cls.params), n=1)
            errors.append(GraphError(f"unknown parameter {name!r} for node type {node_cls.type_id}", node=node_id,
                                     pointer=f"{base}/{name}", hint=f"did you mean {close[0]!r}?" if close else None))
    for name, spec in node_cls.params.items():
        if name in given:
            msg = check_param(spec, given[name])
            if msg:
                errors.append(GraphError(f"parameter {name!r} {msg}", node=node_id, pointer=f"{base}/{name}"))
            out[name] = given[name]
            if spec.type == "path" and isinstance(given[name], str) and not msg:
                import os

                try:
                    out[name] = resolve_path(given[name], base_dir or os.getcwd())
                except (ValueError, OSError) as e:
                    errors.append(GraphError(f"parameter {name!r} {e}", node=node_id, pointer=f"{base}/{name}"))
        elif spec.required:
            errors.append(GraphError(f"missing required parameter {name!r} ({spec.doc})", node=node_id,
                                     pointer=f"{base}/{name}"))
        else:
            out[name] = spec.default
    if errors:
        raise ValidationErrors(errors)
    return out
