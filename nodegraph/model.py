"""The in-memory graph: frozen-ish dataclasses built from a validated graph document."""
from __future__ import annotations

import copy
import hashlib
from dataclasses import dataclass, field
from typing import Any

from .types import canonical_json

FORMAT = "nodegraph"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class PortRef:
    node: str
    port: str

    @classmethod
    def parse(cls, text: str) -> PortRef:
        node, _, port = text.partition(".")
        return cls(node, port)

    def __str__(self) -> str:
        return f"{self.node}.{self.port}"


@dataclass(frozen=True)
class ParamRef:
    """A reference to a graph parameter, ``{"param": name}``."""

    name: str


def is_param_ref(v: Any) -> bool:
    return isinstance(v, dict) and set(v) == {"param"} and isinstance(v["param"], str)


@dataclass
class NodeInst:
    id: str
    type: str
    params: dict = field(default_factory=dict)  # literal values or ParamRef
    inputs: dict = field(default_factory=dict)  # port -> PortRef | ParamRef
    version: int | None = None


@dataclass
class Graph:
    name: str
    params: dict  # name -> spec dict {"type", "default", ...}
    nodes: dict  # id -> NodeInst (file order)
    outputs: dict  # name -> PortRef
    doc: dict  # the original document
    source: str | None = None  # path, if loaded from a file

    def hash(self) -> str:
        """SHA-256 of the canonical JSON of the graph document (without the editor-only "ui")."""
        d = {k: v for k, v in self.doc.items() if k != "ui"}
        return hashlib.sha256(canonical_json(d).encode()).hexdigest()

    def copy(self) -> Graph:
        return Graph(self.name, copy.deepcopy(self.params),
                     {k: NodeInst(n.id, n.type, dict(n.params), dict(n.inputs), n.version)
                      for k, n in self.nodes.items()},
                     dict(self.outputs), copy.deepcopy(self.doc), self.source)

    def upstream(self, node_id: str) -> list[str]:
        return [r.node for r in self.nodes[node_id].inputs.values() if isinstance(r, PortRef)]


def graph_from_doc(doc: dict, source: str | None = None) -> Graph:
    nodes = {}
    for nid, nd in doc.get("nodes", {}).items():
        params = {k: (ParamRef(v["param"]) if is_param_ref(v) else v) for k, v in (nd.get("params") or {}).items()}
        inputs = {}
        for port, v in (nd.get("inputs") or {}).items():
            inputs[port] = PortRef.parse(v["from"]) if "from" in v else ParamRef(v["param"])
        nodes[nid] = NodeInst(nid, nd["type"], params, inputs, nd.get("version"))
    outputs = {k: PortRef.parse(v) for k, v in (doc.get("outputs") or {}).items()}
    return Graph(doc["name"], dict(doc.get("params") or {}), nodes, outputs, doc, source)
