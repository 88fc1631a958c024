"""The Python API, mirroring the CLI: ``load_graph``, ``validate_graph``, ``plan``, ``run``."""
from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .cache import CorruptEntry, Store
from .errors import UserError, ValidationErrors
from .events import Events, TerminalPrinter
from .execute import NodeState, Runner
from .model import Graph, PortRef
from .plan import Target, input_digests, needed_nodes, node_key, resolve_targets
from .registry import Registry, default_registry
from .report import (
    check_output_folder,
    encode_output_file,
    render_markdown,
    report_json,
    versions,
    write_failed_report,
    write_output_folder,
)
from .schema import load_graph as _load_graph
from .validate import Resolved, apply_overrides, check, validate


def load_graph(path_or_dict: Any) -> Graph:
    """Parse and schema-check a graph file (path) or document (dict)."""
    if isinstance(path_or_dict, Graph):
        return path_or_dict
    return _load_graph(path_or_dict)


def validate_graph(graph: Any, registry: Registry | None = None, overrides: dict | None = None) -> list:
    """All validation errors (empty list if the graph is valid)."""
    try:
        g = load_graph(graph)
        g, values = apply_overrides(g, overrides)
    except ValidationErrors as e:
        return list(e.errors)
    except UserError as e:
        return [e]
    return validate(g, registry or default_registry(), values)[1]


def prepare(graph: Any, overrides: dict | None = None, registry: Registry | None = None) -> Resolved:
    g, values = apply_overrides(load_graph(graph), overrides)
    return check(g, registry or default_registry(), values)


class NodeOutputs(Mapping):
    """``result.node_outputs[node_id][port]``: values of every node that ran or hit, loaded on access."""

    def __init__(self, states: dict[str, NodeState], store: Store | None):
        self._states, self._store = states, store

    def __getitem__(self, nid: str) -> dict:
        st = self._states[nid]
        if st.values is None:
            if st.entry is None or self._store is None:
                raise KeyError(f"values of node {nid!r} were released (run with the cache to keep them)")
            st.values = self._store.load(st.entry)
        return st.values

    def __iter__(self):
        return iter(self._states)

    def __len__(self) -> int:
        return len(self._states)


@dataclass
class RunResult:
    outputs: dict
    report: dict
    node_outputs: Mapping = field(default_factory=dict)
    out_dir: Path | None = None


@dataclass
class PlanRow:
    node: str
    type: str
    key: str | None
    action: str  # "cached" | "compute" | "compute (impure)" | "compute (upstream changes)"


def plan(graph: Any, overrides: dict | None = None, targets: list[str] | None = None, cache_dir=None,
         use_cache: bool = True, registry: Registry | None = None) -> list[PlanRow]:
    """What a run would compute and what is cached, without running anything."""
    res = prepare(graph, overrides, registry)
    tgts = resolve_targets(res, targets)
    store = Store.open(cache_dir, use_cache, memory=False)
    rows: list[PlanRow] = []
    digests: dict[str, dict | None] = {}
    for nid in needed_nodes(res, tgts):
        cls = res.classes[nid]
        known = all(digests.get(r.node) is not None for r in res.graph.nodes[nid].inputs.values()
                    if isinstance(r, PortRef))
        if not known:
            input_digests(res, nid, lambda r: None)  # still check that parameter inputs hash
            rows.append(PlanRow(nid, cls.type_id, None, "compute (upstream changes)"))
            digests[nid] = None
            continue
        key = node_key(cls, res.params[nid], input_digests(res, nid, lambda r: digests[r.node][r.port]), nid)
        entry = None
        if cls.pure and store is not None:
            try:
                entry = store.lookup(key)
            except CorruptEntry:
                entry = None
        if not cls.pure:
            rows.append(PlanRow(nid, cls.type_id, key, "compute (impure)"))
            digests[nid] = None
        elif entry is not None:
            rows.append(PlanRow(nid, cls.type_id, key, "cached"))
            digests[nid] = entry.digests
        else:
            rows.append(PlanRow(nid, cls.type_id, key, "compute"))
            digests[nid] = None
    return rows


def graph_slug(graph_name: str) -> str:
    """A folder name for a graph: its name up to the first ':', unsafe characters replaced by '_'."""
    import re

    head = graph_name.split(":", 1)[0].strip()
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", head).strip("._")
    return slug or "graph"


def default_out_dir(graph_name: str) -> Path:
    return Path("out") / graph_slug(graph_name)


def run(graph: Any, overrides: dict | None = None, targets: list[str] | None = None, out_dir=None,
        cache_dir=None, use_cache: bool = True, *, registry: Registry | None = None, events: Events | None = None,
        quiet: bool = True, cancel_event: threading.Event | None = None, force: bool = False) -> RunResult:
    """Run a graph (path, dict or Graph). Only what ``targets`` need is computed (default: all named outputs).

    overrides: ``{"node.param": value, "graph_param": value}``; out_dir: where to write outputs and
    report.json/report.md (None: write nothing; a folder that is neither new, empty nor written by nodegraph
    before is refused with UserError unless ``force``, and then only nodegraph's files in it are replaced,
    see :func:`nodegraph.report.check_output_folder`); cache_dir: disk cache root (None: the default location).
    Returns ``RunResult(outputs by target name, report dict, node_outputs[node][port], out_dir)``.
    """
    t_start = time.time()
    if out_dir is not None:
        check_output_folder(out_dir, force)  # before any work: a refused folder costs nothing
    g0 = load_graph(graph)
    res = prepare(g0, overrides, registry)
    tgts = resolve_targets(res, targets)
    if events is None:
        events = Events(TerminalPrinter(quiet=quiet))
    store = Store.open(cache_dir, use_cache)
    runner = Runner(res, store, events, cancel_event)
    report = base_report(res, overrides, tgts, store)
    t0 = time.perf_counter()
    from .invoke import TRACEBACK_DIR

    token = TRACEBACK_DIR.set(str(Path(out_dir).absolute()) if out_dir is not None else None)
    try:
        states = runner.run(tgts)
        outputs = {t.name: runner.value(t.ref) for t in tgts}
    except BaseException as e:
        report.update(status="failed", wall_s=time.perf_counter() - t0, warnings=runner.warnings,
                      nodes={n: s.report() for n, s in runner.states.items()},
                      error=e.as_dict() if hasattr(e, "as_dict") else {"message": f"{type(e).__name__}: {e}"})
        if out_dir is not None and not isinstance(e, KeyboardInterrupt):
            try:
                write_failed_report(out_dir, report)
            except OSError:
                pass
        raise
    finally:
        TRACEBACK_DIR.reset(token)
    report.update(status="ok", wall_s=time.perf_counter() - t0, warnings=runner.warnings,
                  nodes={n: s.report() for n, s in states.items()},
                  skipped=[n for n in res.order if n not in states])
    report["summary"] = summary_table(res.graph, report["nodes"])
    report["outputs"] = {}
    files: dict[str, bytes] = {}
    for t in tgts:
        st = states[t.ref.node]
        o = {"from": str(t.ref), "type": st.types.get(t.ref.port), "digest": st.digests.get(t.ref.port)}
        if out_dir is not None:
            name, data = encode_output_file(t.name, st.types[t.ref.port], outputs[t.name])
            files[name] = data
            o["file"] = name
        report["outputs"][t.name] = o
    report["started"] = t_start
    out_path = None
    if out_dir is not None:
        files["report.json"] = report_json(report)
        files["report.md"] = render_markdown(report).encode()
        out_path = write_output_folder(out_dir, files, force=force)
    events.emit("run_finished", status="ok", wall_s=report["wall_s"], out_dir=str(out_path) if out_path else None)
    return RunResult(outputs, report, NodeOutputs(states, store), out_path)


def summary_table(graph, nodes: dict) -> dict:
    """The graph's ``"summary"`` ({label: "node.metric"}) resolved against the nodes' metrics; a metric
    that a node did not report (or a node that did not run) is ``None``."""
    out = {}
    for label, ref in (graph.doc.get("summary") or {}).items():
        node, key = ref.split(".", 1)
        out[label] = (nodes.get(node, {}).get("metrics") or {}).get(key)
    return out


def base_report(res: Resolved, overrides, tgts: list[Target], store: Store | None) -> dict:
    return {"format": "nodegraph-report", "format_version": 1, "graph": res.graph.name,
            "source": res.graph.source, "graph_hash": res.graph.hash(), "overrides": dict(overrides or {}),
            "params": res.values, "targets": [f"{t.name}={t.ref}" if t.name != str(t.ref) else t.name for t in tgts],
            "cache_dir": str(store.disk.root) if store is not None and store.disk is not None else None,
            "versions": versions(), "status": "running", "wall_s": 0.0, "nodes": {}}
