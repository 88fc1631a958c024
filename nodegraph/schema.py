"""Loading graph files: JSON parsing (errors with line/column), format checks, JSON Schema validation.

The schema is ``graph.schema.json`` in this package (format_version 1). Every error is a
:class:`~nodegraph.errors.GraphError` carrying a JSON pointer (and the node id when inside a node).
"""
from __future__ import annotations

import json
import math
import os
from functools import cache
from importlib import resources
from typing import Any

from .errors import GraphError, ValidationErrors
from .model import FORMAT, FORMAT_VERSION, Graph, graph_from_doc


@cache
def graph_schema() -> dict:
    return json.loads(resources.files("nodegraph").joinpath("graph.schema.json").read_text(encoding="utf-8"))


def pointer(path) -> str:
    """JSON pointer (RFC 6901) of a sequence of keys (each cut to 80 characters)."""
    return "".join("/" + _cut(p, 80).replace("~", "~0").replace("/", "~1") for p in path)


#: deepest nesting of lists and objects a graph document may have (a polygon is 3 levels inside a node)
MAX_DEPTH = 32


class _NonJSON:
    """What ``NaN``, ``Infinity`` and ``-Infinity`` parse to: they are not JSON (JSON.parse rejects them)."""

    def __init__(self, text: str):
        self.text = text


def _pairs_hook(dups: list):
    def hook(pairs):
        d = dict(pairs)
        if len(d) != len(pairs):
            seen: set = set()
            keys = [k for k, _ in pairs if k in seen or seen.add(k)]
            dups.append((d, list(dict.fromkeys(keys))))
        return d
    return hook


def parse_json(text: str, source: str) -> tuple[Any, list]:
    """``json.loads`` that records duplicate keys (returned as [(object, [keys])]) and parses NaN/Infinity
    into markers instead of floats. Raises GraphError for malformed or unparseable text."""
    dups: list = []
    try:
        return json.loads(text, object_pairs_hook=_pairs_hook(dups), parse_constant=_NonJSON), dups
    except json.JSONDecodeError as e:
        raise GraphError(f"{source}: malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise GraphError(f"{source}: JSON nested too deeply (more than {MAX_DEPTH} levels are never needed)") \
            from None
    except ValueError as e:  # e.g. an integer of more than 4300 digits
        raise GraphError(f"{source}: JSON value cannot be read: {str(e)[:200]}") from None


def document_errors(doc: Any, dups: list = (), base: tuple = (), max_depth: int = MAX_DEPTH) -> list[GraphError]:
    """Errors of a parsed document that JSON Schema cannot see, each with its JSON pointer: duplicate keys,
    NaN/Infinity (literals, or non-finite floats in a dict given from Python), strings that are not valid
    Unicode (lone surrogates), nesting deeper than ``max_depth``. Iterative: any depth is safe."""
    errors: list[GraphError] = []
    dup_of = {id(d): keys for d, keys in dups}
    stack = [(doc, list(base))]
    while stack and len(errors) < 20:
        v, path = stack.pop()
        if len(path) - len(base) > max_depth:
            errors.append(_err(f"nested more than {max_depth} levels deep", path))
            continue
        if isinstance(v, dict):
            for k in dup_of.get(id(v), ()):
                errors.append(_err(f"duplicate key {_cut(k)!r} (JSON objects must not repeat a key; the "
                                   "file is ambiguous)", path + [k]))
            for k, x in v.items():
                if isinstance(k, str) and not _unicode_ok(k):
                    errors.append(_err("a key is not valid Unicode (lone surrogate escape)", path))
                    continue
                stack.append((x, path + [k]))
        elif isinstance(v, list):
            stack.extend((x, path + [i]) for i, x in enumerate(v))
        elif isinstance(v, _NonJSON):
            errors.append(_err(f"{v.text} is not a JSON number (use a finite number, or null)", path))
        elif isinstance(v, float) and not math.isfinite(v):
            errors.append(_err(f"{v!r} is not a JSON number (use a finite number, or null)", path))
        elif isinstance(v, str) and not _unicode_ok(v):
            errors.append(_err("a string that is not valid Unicode (lone surrogate escape)", path))
        elif not (v is None or isinstance(v, (bool, int, float, str))):
            errors.append(_err(f"a value of type {type(v).__name__} is not JSON data", path))
    return sorted(errors, key=lambda e: e.pointer or "")


def _unicode_ok(s: str) -> bool:
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _cut(s: Any, n: int = 60) -> str:
    s = str(s)
    return s if len(s) <= n else s[:n] + f"... ({len(s)} characters)"


def _err(msg: str, path: list) -> GraphError:
    node = str(path[1]) if len(path) >= 2 and path[0] == "nodes" else None
    return GraphError(msg, node=node, pointer=pointer(path))


def parse_json_text(text: str, source: str) -> Any:
    doc, dups = parse_json(text, source)
    errors = document_errors(doc, dups)
    if errors:
        raise ValidationErrors(errors)
    return doc


def load_document(path_or_dict: Any) -> tuple[dict, str | None]:
    if isinstance(path_or_dict, dict):
        return path_or_dict, None
    try:
        path = os.fspath(path_or_dict)
    except TypeError:
        raise GraphError(f"a graph is a file path or a dict, got {type(path_or_dict).__name__}") from None
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        raise GraphError(f"graph file not found: {path}") from None
    except OSError as e:
        raise GraphError(f"cannot read graph file {path}: {e}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        col = e.start - (raw.rfind(b"\n", 0, e.start) + 1) + 1
        raise GraphError(f"{path}: not UTF-8 text at line {line}, column {col} (byte {e.start}: {e.reason})",
                         hint="save the graph file as UTF-8") from None
    return parse_json_text(text, path), path


def schema_errors(doc: Any) -> list[GraphError]:
    """Format checks and JSON Schema errors, each with its JSON pointer."""
    if not isinstance(doc, dict):
        return [GraphError(f"a graph file must be a JSON object, got {type(doc).__name__}", pointer="")]
    errors = document_errors(doc)
    if errors:
        return errors
    if doc.get("format") != FORMAT:
        return [GraphError(f'not a nodegraph file: "format" must be "{FORMAT}", got {doc.get("format")!r}',
                           pointer="/format")]
    fv = doc.get("format_version")
    if isinstance(fv, int) and not isinstance(fv, bool) and fv > FORMAT_VERSION:
        return [GraphError(f"format_version {fv} is newer than this engine understands (<= {FORMAT_VERSION})",
                           pointer="/format_version", hint="upgrade nodegraph to read this file")]
    import jsonschema

    validator = jsonschema.Draft202012Validator(graph_schema())
    errors = []
    for err in sorted(validator.iter_errors(doc), key=lambda e: list(map(str, e.absolute_path))):
        path = list(err.absolute_path)
        node = str(path[1]) if len(path) >= 2 and path[0] == "nodes" else None
        msg = err.message
        if err.validator == "oneOf" and len(path) >= 4 and path[2] == "inputs":
            msg = (f"input {path[3]!r} must be a link {{\"from\": \"<node>.<port>\"}} or a graph parameter "
                   f"{{\"param\": \"<name>\"}} (literal values go in \"params\"), got {json.dumps(err.instance)}")
        elif err.validator == "pattern" and path and path[-1] == "from":
            msg = f"a link must look like \"<node id>.<output port>\", got {err.instance!r}"
        errors.append(GraphError(_cut(msg, 300), node=node, pointer=pointer(path)))
    return errors


def load_graph(path_or_dict: Any) -> Graph:
    """Read and schema-check a graph (a path or an already-parsed dict). Raises GraphError/ValidationErrors.

    Semantic checks against the node catalogue are done by :func:`nodegraph.validate.validate`."""
    doc, source = load_document(path_or_dict)
    errors = schema_errors(doc)
    if errors:
        raise ValidationErrors(errors)
    return graph_from_doc(doc, source)
