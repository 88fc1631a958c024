"""Run one node with given inputs, for node-level unit tests: ``run_node(NodeCls, inputs, params)``."""
from __future__ import annotations

from typing import Any

from .invoke import check_outputs, with_warnings
from .node import Context, Node
from .params import resolve_params


def run_node(node_cls: type[Node], inputs: dict[str, Any] | None = None, params: dict[str, Any] | None = None,
             node_id: str = "node") -> tuple[dict, dict]:
    """Run ``node_cls`` once: parameters are validated and defaulted exactly as in a graph run,
    outputs are checked against their declared port types. Returns ``(outputs, metrics)``."""
    inputs = dict(inputs or {})
    unknown = set(inputs) - set(node_cls.inputs)
    if unknown:
        raise TypeError(f"{node_cls.type_id}: unknown inputs {sorted(unknown)}")
    for name, port in node_cls.inputs.items():
        if name not in inputs:
            if port.required:
                raise TypeError(f"{node_cls.type_id}: missing required input {name!r}")
            inputs[name] = None
    resolved = resolve_params(node_cls, dict(params or {}), node_id=node_id)
    ctx = Context(node_id)
    outputs, metrics = node_cls.call_run(ctx, inputs, resolved)
    check_outputs(node_cls, outputs, node_id)
    return outputs, with_warnings(metrics or {}, ctx.warnings)
