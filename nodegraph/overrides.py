"""Parameter values given on the command line (``--set NAME=VALUE``, ``--grid NAME=v1,v2``): parsed as JSON
where they parse, else taken as strings, with the same checks as a graph file's values."""
from __future__ import annotations

from typing import Any

from .errors import GraphError, UserError


def parse_value(text: str) -> Any:
    """--set VALUE: JSON if it parses, else the string itself. NaN/Infinity, duplicate keys and absurd
    nesting are errors (exit 2)."""
    from .schema import document_errors, parse_json

    try:
        value, dups = parse_json(text, "--set")
    except GraphError:
        return text
    errors = document_errors(value, dups)
    if errors:
        e = errors[0]
        raise UserError(f"--set value {text[:60]!r}{'...' if len(text) > 60 else ''}: {e.message}"
                        + (f" (at {e.pointer})" if e.pointer else ""))
    return value


def parse_sets(items: list[str] | None) -> dict:
    """``--set`` items ``NAME=VALUE`` (repeatable) as a dict of overrides, each value by :func:`parse_value`."""
    out = {}
    for item in items or []:
        name, eq, value = item.partition("=")
        if not eq or not name:
            raise UserError(f"--set {item!r}: expected NAME=VALUE or NODE.PARAM=VALUE")
        out[name.strip()] = parse_value(value)
    return out
