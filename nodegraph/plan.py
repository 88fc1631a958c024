"""Targets, pruning, topological order and cache keys.

Cache key of a node = SHA-256 over its type id, its declared version, its canonical parameters, the
digests of its input values (upstream output digests, or digests of the graph parameters feeding it), the
fingerprint of the code computing it and the environment fingerprints that concern it
(:mod:`nodegraph.fingerprint`).
Because keys are built from *digests* rather than upstream keys, an upstream node that reruns and
reproduces its output lets its consumers hit ("early cutoff").
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import GraphError, UserError, ValidationErrors
from .model import ParamRef, PortRef
from .node import Node
from .types import _to_jsonable, canonical_json, get_type
from .validate import Resolved

KEY_SCHEME = "nodegraph-key-v2"


@dataclass(frozen=True)
class Target:
    name: str  # file name stem of the output (named output, or "node.port")
    ref: PortRef


def resolve_targets(res: Resolved, targets: list[str] | None) -> list[Target]:
    """Named outputs by default (or every output port of the sinks if the graph names none)."""
    g = res.graph
    if not targets:
        if g.outputs:
            return [Target(n, r) for n, r in g.outputs.items()]
        consumed = {r.node for n in g.nodes.values() for r in n.inputs.values() if isinstance(r, PortRef)}
        return [Target(f"{nid}.{p}", PortRef(nid, p)) for nid in res.order if nid not in consumed
                for p in res.classes[nid].outputs]
    out, errors = [], []
    for t in targets:
        if t in g.outputs:
            out.append(Target(t, g.outputs[t]))
            continue
        ref = PortRef.parse(t)
        if ref.node not in g.nodes:
            import difflib

            c = difflib.get_close_matches(t, list(g.outputs) + [f"{n}." for n in g.nodes], n=1)
            errors.append(GraphError(f"--target {t}: no named output or node {ref.node!r}",
                                     pointer=f"/nodes/{ref.node}", hint=f"did you mean {c[0]!r}?" if c else None))
        elif not ref.port:
            out.extend(Target(f"{ref.node}.{p}", PortRef(ref.node, p)) for p in res.classes[ref.node].outputs)
        elif ref.port not in res.classes[ref.node].outputs:
            errors.append(GraphError(f"--target {t}: node {ref.node!r} has no output {ref.port!r}", node=ref.node,
                                     pointer=f"/nodes/{ref.node}",
                                     hint=f"outputs: {', '.join(res.classes[ref.node].outputs)}"))
        else:
            named = next((n for n, r in g.outputs.items() if r == ref), None)
            out.append(Target(named or t, ref))
    if errors:
        raise ValidationErrors(errors)
    return out


def needed_nodes(res: Resolved, targets: list[Target]) -> list[str]:
    """The nodes the targets need, in topological order."""
    need: set[str] = set()
    stack = [t.ref.node for t in targets]
    while stack:
        n = stack.pop()
        if n in need:
            continue
        need.add(n)
        stack.extend(res.graph.upstream(n))
    return [n for n in res.order if n in need]


def canonical_params(cls: type[Node], params: dict) -> dict:
    """Parameters as they enter the key: float-typed parameters as floats (so 1 and 1.0 key alike)."""
    out = {}
    for k, v in params.items():
        spec = cls.params.get(k)
        if spec is not None and spec.type == "float" and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        out[k] = _to_jsonable(v)
    return out


def param_input_value(value: Any, port_type: str) -> Any:
    """A graph parameter's value as it is passed to an input port (JSON list -> numpy for array ports)."""
    if port_type == "array" and not isinstance(value, np.ndarray):
        return np.asarray(value)
    if port_type == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def param_input_digest(value: Any, port_type: str, node: str, port: str) -> str:
    try:
        t = get_type(port_type if port_type != "any" else "json")
        v = param_input_value(value, t.name)
        t.check(v)
        return t.digest(v)
    except (TypeError, ValueError, KeyError) as e:
        raise UserError(f"input {port!r} cannot be hashed for the cache key: {e}", node=node,
                        pointer=f"/nodes/{node}/inputs/{port}") from None


def node_key(cls: type[Node], params: dict, input_digests: dict[str, str | None], node: str) -> str:
    from .fingerprint import code_fingerprint, environment_fingerprint

    doc = {"scheme": KEY_SCHEME, "type": cls.type_id, "version": cls.version,
           "params": canonical_params(cls, params), "inputs": input_digests,
           "code": code_fingerprint(cls), "env": environment_fingerprint(cls)}
    try:
        text = canonical_json(doc)
    except (TypeError, ValueError) as e:
        raise UserError(f"parameters cannot be hashed for the cache key: {e}", node=node,
                        pointer=f"/nodes/{node}/params") from None
    return hashlib.sha256(text.encode()).hexdigest()


def input_digests(res: Resolved, nid: str, upstream_digest) -> dict[str, str | None]:
    """Digest of every declared input of ``nid``; ``upstream_digest(PortRef)`` returns an upstream digest
    (or None if unknown yet). Absent optional inputs digest as None."""
    return map_inputs(res, nid, upstream_digest,
                      lambda value, spec, port: param_input_digest(value, spec.type, nid, port))


def input_values(res: Resolved, nid: str, upstream_value) -> dict[str, Any]:
    return map_inputs(res, nid, upstream_value, lambda value, spec, port: param_input_value(value, spec.type))


def map_inputs(res: Resolved, nid: str, on_link, on_param) -> dict[str, Any]:
    """For every declared input port of ``nid``: None if it is not connected, ``on_link(PortRef)`` for a
    link, ``on_param(graph parameter value, port spec, port)`` for a graph parameter."""
    cls = res.classes[nid]
    inst = res.graph.nodes[nid]
    out: dict[str, Any] = {}
    for port, spec in cls.inputs.items():
        ref = inst.inputs.get(port)
        if ref is None:
            out[port] = None
        elif isinstance(ref, PortRef):
            out[port] = on_link(ref)
        else:
            assert isinstance(ref, ParamRef)
            out[port] = on_param(res.values[ref.name], spec, port)
    return out


def recipe_key(res: Resolved, nid: str, memo: dict[str, str]) -> str:
    """A key from the recipe alone (type, version, params, upstream recipe keys, graph parameter values):
    equal recipes give equal results, so the sweep shares them before anything ran."""
    if nid in memo:
        return memo[nid]
    cls = res.classes[nid]
    ins = map_inputs(res, nid, lambda ref: ["link", recipe_key(res, ref.node, memo), ref.port],
                     lambda value, spec, port: ["value", param_input_digest(value, spec.type, nid, port)])
    doc = {"scheme": "nodegraph-recipe-v1", "type": cls.type_id, "version": cls.version,
           "params": canonical_params(cls, res.params[nid]), "inputs": ins, "pure": bool(cls.pure)}
    memo[nid] = hashlib.sha256(canonical_json(doc).encode()).hexdigest()
    return memo[nid]
