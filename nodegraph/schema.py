"""Loading graph files: JSON parsing (errors with line/column), format checks, JSON Schema validation.

The schema is ``graph.schema.json`` in this package (format_version 1). Every error is a
:class:`~nodegraph.errors.GraphError` carrying a JSON pointer (and the node id when inside a node).
"""
from __future__ import annotations

import json
import os
from functools import lru_cache
from importlib import resources
from typing import Any

from .errors import GraphError, ValidationErrors
from .model import FORMAT, FORMAT_VERSION, Graph, graph_from_doc


@lru_cache(maxsize=None)
def graph_schema() -> dict:
    return json.loads(resources.files("nodegraph").joinpath("graph.schema.json").read_text(encoding="utf-8"))


def pointer(path) -> str:
    """JSON pointer (RFC 6901) of a sequence of keys."""
    return "".join("/" + str(p).replace("~", "~0").replace("/", "~1") for p in path)


def parse_json_text(text: str, source: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise GraphError(f"{source}: malformed JSON at line {e.lineno}, column {e.colno}: {e.msg}") from None


def load_document(path_or_dict: Any) -> tuple[dict, str | None]:
    if isinstance(path_or_dict, dict):
        return path_or_dict, None
    path = os.fspath(path_or_dict)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError:
        raise GraphError(f"graph file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise GraphError(f"cannot read graph file {path}: {e}") from None
    return parse_json_text(text, path), path


def schema_errors(doc: Any) -> list[GraphError]:
    """Format checks and JSON Schema errors, each with its JSON pointer."""
    if not isinstance(doc, dict):
        return [GraphError(f"a graph file must be a JSON object, got {type(doc).__name__}", pointer="")]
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
        errors.append(GraphError(msg, node=node, pointer=pointer(path)))
    return errors


def load_graph(path_or_dict: Any) -> Graph:
    """Read and schema-check a graph (a path or an already-parsed dict). Raises GraphError/ValidationErrors.

    Semantic checks against the node catalogue are done by :func:`nodegraph.validate.validate`."""
    doc, source = load_document(path_or_dict)
    errors = schema_errors(doc)
    if errors:
        raise ValidationErrors(errors)
    return graph_from_doc(doc, source)
