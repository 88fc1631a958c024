"""Semantic validation of a graph against the node catalogue, and parameter overrides.

All errors are collected (not only the first); each names the node id and the JSON pointer.
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any

from .errors import GraphError, UserError, ValidationErrors
from .model import Graph, ParamRef, PortRef
from .node import Node, Param
from .params import check_param, resolve_params
from .registry import Registry, default_registry
from .types import TYPES, is_compatible

#: which graph-parameter types may feed which input port types (besides equal names / int->float)
_PARAM_TO_PORT = {("array", "array"), ("float", "float"), ("int", "float"), ("json", "json")}


def _close(name: str, choices) -> str | None:
    c = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.5)
    return f"did you mean {c[0]!r}?" if c else None


def graph_param_spec(spec: dict) -> Param:
    choices = spec.get("choices")
    return Param(spec["type"], default=spec.get("default"), unit=spec.get("unit", ""), doc=spec.get("doc", ""),
                 min=spec.get("min"), max=spec.get("max"), choices=tuple(choices) if choices is not None else None)


def graph_dir(graph: Graph) -> str:
    """The folder ``path`` parameters are relative to: the graph file's, else the current directory."""
    import os

    return os.path.dirname(os.path.abspath(graph.source)) if graph.source else os.getcwd()


@dataclass
class Resolved:
    """A validated graph: node classes, the final parameter values, the graph parameter values."""

    graph: Graph
    classes: dict[str, type[Node]] = field(default_factory=dict)
    params: dict[str, dict] = field(default_factory=dict)  # node id -> resolved params (defaults filled)
    values: dict[str, Any] = field(default_factory=dict)  # graph param -> value
    order: list[str] = field(default_factory=list)  # topological order of all nodes


def apply_overrides(graph: Graph, overrides: dict[str, Any] | None) -> tuple[Graph, dict[str, Any]]:
    """Apply ``{"node.param": v, "graph_param": v}``. Returns (new graph, graph param values)."""
    from .schema import document_errors

    graph = graph.copy()
    values = {k: spec.get("default") for k, spec in graph.params.items()}
    errors: list[UserError] = []
    for key, value in (overrides or {}).items():
        bad = document_errors(value)
        if bad:
            nid, dot, pname = str(key).partition(".")
            base = f"/nodes/{nid}/params/{pname}" if dot else f"/params/{key}"
            errors.extend(GraphError(f"--set {str(key)[:80]}: {b.message}", node=nid if dot else None,
                                     pointer=base + (b.pointer or "")) for b in bad[:3])
            continue
        if "." in key:
            nid, _, pname = key.partition(".")
            if nid not in graph.nodes:
                errors.append(GraphError(f"--set {key}: no node {nid!r} in the graph", pointer=f"/nodes/{nid}",
                                         hint=_close(nid, graph.nodes)))
                continue
            graph.nodes[nid].params[pname] = value
            graph.doc.setdefault("nodes", {}).setdefault(nid, {}).setdefault("params", {})[pname] = value
        else:
            if key not in graph.params:
                hint = _close(key, list(graph.params))
                if hint is None:
                    hint = ("to set a node parameter use NODE.PARAM" if not graph.params
                            else f"graph parameters: {', '.join(graph.params)}; node parameters are set as NODE.PARAM")
                errors.append(GraphError(f"--set {key}: unknown graph parameter {key!r}", pointer=f"/params/{key}",
                                         hint=hint))
                continue
            values[key] = value
            graph.doc.setdefault("params", {})[key] = dict(graph.doc["params"][key], default=value)
    if errors:
        raise ValidationErrors(errors)
    return graph, values


def find_cycle(graph: Graph) -> list[str] | None:
    """Return one cycle as a node list [a, b, ..., a] or None (links to unknown nodes are ignored)."""
    WHITE, GREY, BLACK = 0, 1, 2
    color = {n: WHITE for n in graph.nodes}
    stack: list[str] = []

    def visit(n: str):
        color[n] = GREY
        stack.append(n)
        for up in graph.upstream(n):
            if up not in color:
                continue
            if color[up] == GREY:
                return stack[stack.index(up):] + [up]
            if color[up] == WHITE:
                c = visit(up)
                if c:
                    return c
        stack.pop()
        color[n] = BLACK
        return None

    for n in graph.nodes:
        if color[n] == WHITE:
            c = visit(n)
            if c:
                # c follows links downstream->upstream; report in data-flow order
                return list(reversed(c))
    return None


def toposort(graph: Graph) -> list[str]:
    order: list[str] = []
    seen: set[str] = set()

    def visit(n: str):
        if n in seen:
            return
        seen.add(n)
        for up in graph.upstream(n):
            if up in graph.nodes:
                visit(up)
        order.append(n)

    for n in graph.nodes:
        visit(n)
    return order


def validate(graph: Graph, registry: Registry | None = None,
             values: dict | None = None) -> tuple[Resolved, list[GraphError]]:
    """Check everything that can be checked before running. Returns (resolved, errors).

    The checks run in this order (and report in it): graph parameters, node types, then per node its
    parameters, input links and declared outputs, then cycles, the graph's outputs and its summary.
    """
    registry = registry or default_registry()
    res = Resolved(graph)
    if values is None:
        values = {k: spec.get("default") for k, spec in graph.params.items()}
    res.values = dict(values)

    errors = _graph_param_errors(graph, values)
    errors += _resolve_classes(graph, registry, res)
    for nid in graph.nodes:
        cls = res.classes.get(nid)
        if cls is None:
            continue
        errors += _node_params(graph, nid, cls, values, res)
        errors += _input_errors(graph, nid, cls, res.classes)
        errors += _output_type_errors(nid, cls)
    cycle = find_cycle(graph)
    if cycle:
        errors.append(_cycle_error(graph, cycle))
    else:
        res.order = toposort(graph)
    errors += _graph_output_errors(graph, res.classes)
    errors += _summary_errors(graph)
    return res, errors


def _graph_param_errors(graph: Graph, values: dict) -> list[GraphError]:
    """Each graph parameter's value checked against its declared type and bounds."""
    errors = []
    for name, spec in graph.params.items():
        msg = check_param(graph_param_spec(spec), values.get(name))
        if msg:
            errors.append(GraphError(f"graph parameter {name!r} {msg}", pointer=f"/params/{name}"))
    return errors


def _resolve_classes(graph: Graph, registry: Registry, res: Resolved) -> list[GraphError]:
    """Look up each node's type in the registry into ``res.classes``; an error for each unknown type."""
    errors = []
    for nid, inst in graph.nodes.items():
        cls = registry.get(inst.type)
        if cls is None:
            errors.append(GraphError(f"unknown node type {inst.type!r}", node=nid, pointer=f"/nodes/{nid}/type",
                                     hint=registry.suggest(inst.type)))
            continue
        res.classes[nid] = cls
    return errors


def _node_params(graph: Graph, nid: str, cls: type[Node], values: dict, res: Resolved) -> list[GraphError]:
    """Substitute graph parameter references in node ``nid``'s parameters, then check them against the specs
    and the node type's own checks; the resolved parameters go into ``res.params``."""
    errors = []
    given = {}
    for pname, v in graph.nodes[nid].params.items():
        if not isinstance(v, ParamRef):
            given[pname] = v
        elif v.name in graph.params:
            given[pname] = values.get(v.name)
        else:
            errors.append(GraphError(f"parameter {pname!r} refers to unknown graph parameter {v.name!r}",
                                     node=nid, pointer=f"/nodes/{nid}/params/{pname}/param",
                                     hint=_close(v.name, graph.params)))
    try:
        res.params[nid] = resolve_params(cls, given, node_id=nid, base_dir=graph_dir(graph))
    except ValidationErrors as e:
        errors.extend(e.errors)
    else:
        errors.extend(node_param_errors(cls, res.params[nid], nid))
    return errors


def _input_errors(graph: Graph, nid: str, cls: type[Node], classes: dict[str, type[Node]]) -> list[GraphError]:
    """Node ``nid``'s input links (known port, known source, compatible types) and its missing required inputs."""
    errors = []
    inst = graph.nodes[nid]
    for port, ref in inst.inputs.items():
        ptr = f"/nodes/{nid}/inputs/{port}"
        if port not in cls.inputs:
            errors.append(GraphError(f"unknown input port {port!r} for node type {cls.type_id}", node=nid,
                                     pointer=ptr, hint=_close(port, cls.inputs) or
                                     f"inputs of {cls.type_id}: {', '.join(cls.inputs) or '(none)'}"))
            continue
        in_type = cls.inputs[port].type
        if isinstance(ref, PortRef):
            err = _link_error(graph, nid, port, ref, in_type, classes)
        else:
            err = _param_input_error(graph, nid, port, ref, in_type)
        if err is not None:
            errors.append(err)
    for port, spec in cls.inputs.items():
        if spec.required and port not in inst.inputs:
            doc = f": {spec.doc}" if spec.doc else ""
            errors.append(GraphError(f"missing required input {port!r} ({spec.type}{doc})",
                                     node=nid, pointer=f"/nodes/{nid}/inputs/{port}"))
    return errors


def _link_error(graph: Graph, nid: str, port: str, ref: PortRef, in_type: str,
                classes: dict[str, type[Node]]) -> GraphError | None:
    """The error of input ``port`` of node ``nid`` linked to the output ``ref``, or None if the link is sound."""
    ptr = f"/nodes/{nid}/inputs/{port}/from"
    if ref.node not in graph.nodes:
        return GraphError(f"input {port!r} links to unknown node {ref.node!r}", node=nid, pointer=ptr,
                          hint=_close(ref.node, graph.nodes))
    up_cls = classes.get(ref.node)
    if up_cls is None:
        return None  # already reported as unknown type
    if ref.port not in up_cls.outputs:
        return GraphError(f"input {port!r} links to unknown output port {ref.port!r} of node "
                          f"{ref.node!r} ({up_cls.type_id})", node=nid, pointer=ptr,
                          hint=_close(ref.port, up_cls.outputs) or
                          f"outputs of {up_cls.type_id}: {', '.join(up_cls.outputs) or '(none)'}")
    out_type = up_cls.outputs[ref.port].type
    if not is_compatible(out_type, in_type):
        return GraphError(f"type mismatch: input {port!r} expects {in_type} but {ref} is {out_type}",
                          node=nid, pointer=ptr)
    return None


def _param_input_error(graph: Graph, nid: str, port: str, ref: ParamRef, in_type: str) -> GraphError | None:
    """The error of input ``port`` of node ``nid`` fed by graph parameter ``ref``, or None if it fits."""
    ptr = f"/nodes/{nid}/inputs/{port}/param"
    if ref.name not in graph.params:
        return GraphError(f"input {port!r} refers to unknown graph parameter {ref.name!r}",
                          node=nid, pointer=ptr, hint=_close(ref.name, graph.params))
    ptype = graph.params[ref.name]["type"]
    if not (ptype == in_type or in_type == "any" or (ptype, in_type) in _PARAM_TO_PORT):
        return GraphError(f"type mismatch: input {port!r} expects {in_type} but graph parameter "
                          f"{ref.name!r} is {ptype}", node=nid, pointer=ptr)
    return None


def _output_type_errors(nid: str, cls: type[Node]) -> list[GraphError]:
    """Outputs the node type declares with a type the engine does not know."""
    return [GraphError(f"node type {cls.type_id} declares output {port!r} of unknown type {spec.type!r}",
                       node=nid, pointer=f"/nodes/{nid}/type")
            for port, spec in cls.outputs.items() if spec.type not in TYPES and spec.type != "any"]


def _cycle_error(graph: Graph, cycle: list[str]) -> GraphError:
    """The error for ``cycle`` (from :func:`find_cycle`), pointing at the link that closes it."""
    first, second = cycle[0], cycle[1]
    port = next((p for p, r in graph.nodes[second].inputs.items() if isinstance(r, PortRef) and r.node == first), "")
    return GraphError(f"cycle: {' -> '.join(cycle)}", node=second,
                      pointer=f"/nodes/{second}/inputs/{port}" if port else f"/nodes/{second}")


def _graph_output_errors(graph: Graph, classes: dict[str, type[Node]]) -> list[GraphError]:
    """The graph's named outputs must refer to existing nodes and output ports."""
    errors = []
    for name, ref in graph.outputs.items():
        ptr = f"/outputs/{name}"
        if ref.node not in graph.nodes:
            errors.append(GraphError(f"output {name!r} refers to unknown node {ref.node!r}", pointer=ptr,
                                     hint=_close(ref.node, graph.nodes)))
        elif ref.node in classes and ref.port not in classes[ref.node].outputs:
            errors.append(GraphError(f"output {name!r} refers to unknown output port {ref.port!r} of node {ref.node!r}",
                                     node=ref.node, pointer=ptr, hint=_close(ref.port, classes[ref.node].outputs)))
    return errors


def _summary_errors(graph: Graph) -> list[GraphError]:
    """The graph's ``summary`` entries must refer to existing nodes."""
    errors = []
    for label, ref in (graph.doc.get("summary") or {}).items():
        node = ref.split(".", 1)[0]
        if node not in graph.nodes:
            errors.append(GraphError(f"summary {label!r} refers to unknown node {node!r}", pointer=f"/summary/{label}",
                                     hint=_close(node, graph.nodes)))
    return errors


def node_param_errors(cls: type[Node], params: dict, nid: str) -> list[GraphError]:
    """The node type's own parameter checks (:meth:`Node.check_params`) as GraphErrors with pointers."""
    from .errors import NodeError

    out = []
    for e in cls.check_params(dict(params)) or []:
        if isinstance(e, NodeError):
            ptr = f"/nodes/{nid}/params/{e.param}" if e.param else (f"/nodes/{nid}/inputs/{e.input}" if e.input
                                                                    else f"/nodes/{nid}")
            out.append(GraphError(e.message, node=nid, pointer=ptr, hint=e.hint))
        else:
            out.append(GraphError(str(e), node=nid, pointer=f"/nodes/{nid}"))
    return out


def check(graph: Graph, registry: Registry | None = None, values: dict | None = None) -> Resolved:
    res, errors = validate(graph, registry, values)
    if errors:
        raise ValidationErrors(errors)
    return res
