"""The in-process runner: computes what the targets need, in topological order, with the cache.

* a node whose key is in the cache is a hit; its values are loaded only if something needs them
  (a target, or a downstream node that misses), so a fully cached rerun reads only metadata;
* a corrupted entry is reported as a warning, removed and recomputed;
* impure nodes (``pure = False``) always rerun; early cutoff comes from digest-based keys;
* values no remaining node needs are released.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from .cache import CorruptEntry, Entry, Store, _freeze
from .events import Events
from .invoke import digests_of, invoke
from .model import PortRef
from .plan import Target, input_digests, input_values, needed_nodes, node_key
from .validate import Resolved


@dataclass
class NodeState:
    node: str
    type: str
    version: int
    key: str | None = None
    status: str = "pending"  # hit | miss | impure | skipped | failed
    hit: bool = False
    entry: Entry | None = None
    values: dict | None = None
    digests: dict = field(default_factory=dict)
    types: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    wall_s: float = 0.0
    compute_s: float = 0.0  # the time the result took to compute (for a hit: when it was cached)
    notes: list = field(default_factory=list)

    def report(self) -> dict:
        d = {"type": self.type, "version": self.version, "key": self.key, "cache": self.status,
             "hit": self.hit, "wall_s": round(self.wall_s, 6), "compute_s": round(self.compute_s, 6),
             "metrics": self.metrics,
             "outputs": dict(self.digests)}
        if self.notes:
            d["notes"] = list(self.notes)
        return d


class Runner:
    def __init__(self, res: Resolved, store: Store | None, events: Events | None = None,
                 cancel_event: threading.Event | None = None):
        self.res = res
        self.store = store
        self.events = events or Events()
        self.cancel = cancel_event
        self.states: dict[str, NodeState] = {}
        self.warnings: list[str] = []
        self._keep: set[str] = set()

    def warn(self, msg: str) -> None:
        self.warnings.append(msg)
        self.events.emit("warning", message=msg)

    # -- values -----------------------------------------------------------------------------
    def value(self, ref: PortRef) -> Any:
        st = self.states[ref.node]
        if st.values is None:
            st.values = self._load(st)
        return st.values[ref.port]

    def _load(self, st: NodeState) -> dict:
        if st.entry is not None and self.store is not None:
            try:
                return self.store.load(st.entry)
            except CorruptEntry as e:
                self._discard_corrupt(st, e)
                st.status, st.hit, st.entry = "miss", False, None
        self._compute(st, self._i.get(st.node, 0))
        return st.values

    # -- one node ---------------------------------------------------------------------------
    def _lookup(self, st: NodeState) -> Entry | None:
        if self.store is None:
            return None
        try:
            return self.store.lookup(st.key)
        except CorruptEntry as e:
            self._discard_corrupt(st, e)
            return None

    def _discard_corrupt(self, st: NodeState, e: CorruptEntry) -> None:
        self.warn(f"{e}; recomputing node {st.node!r}")
        self.store.discard(st.key, e)
        st.notes.append("corrupted cache entry recomputed")

    def _compute(self, st: NodeState, i: int) -> None:
        nid = st.node
        cls = self.res.classes[nid]
        self.events.emit("node_started", i=i, n=self._n, node=nid, type=cls.type_id, status=st.status)
        inputs = input_values(self.res, nid, self.value)

        def on_progress(node, message, fields):
            self.events.emit("node_progress", node=node, message=message, fields=fields)

        values, metrics, wall = invoke(cls, nid, self.res.params[nid], inputs, on_progress, self.cancel)
        values = {k: _freeze(v) for k, v in values.items()}
        types, digests = digests_of(cls, values, nid)
        if st.digests and digests != st.digests:
            st.notes.append("recomputed value differs from the cached digest (non-deterministic node?)")
        st.values, st.types, st.digests, st.metrics = values, types, digests, metrics
        st.wall_s += wall
        st.compute_s = wall
        if self.store is not None and cls.pure:
            entry = Entry(st.key, types, digests, metrics, wall, values)
            try:
                self.store.put(entry, info={"node": nid, "type": cls.type_id, "version": cls.version})
            except OSError as e:
                self.warn(f"could not write cache entry for node {nid!r}: {e}")
            st.entry = entry.without_values()
        self.events.emit("node_finished", i=i, n=self._n, node=nid, type=cls.type_id, status=st.status,
                         wall_s=wall)
        self._node_warnings(st)

    def _node_warnings(self, st: NodeState) -> None:
        """A node's own warnings (``metrics["warnings"]``, cached with its result) join the run's."""
        for w in (st.metrics or {}).get("warnings") or []:
            self.warn(f"node {st.node!r}: {w}")

    def run(self, targets: list[Target]) -> dict[str, NodeState]:
        res = self.res
        order = needed_nodes(res, targets)
        self._n = len(order)
        self._i = {nid: i + 1 for i, nid in enumerate(order)}
        self._keep = {t.ref.node for t in targets}
        consumers: dict[str, int] = {n: 0 for n in order}
        for nid in order:
            for up in res.graph.upstream(nid):
                consumers[up] += 1
        self.events.emit("run_started", n=len(order), graph=res.graph.name)
        for i, nid in enumerate(order, 1):
            if self.cancel is not None and self.cancel.is_set():
                from .errors import Cancelled

                raise Cancelled("run cancelled")
            cls = res.classes[nid]
            st = NodeState(nid, cls.type_id, cls.version)
            self.states[nid] = st
            t0 = time.perf_counter()
            digests = input_digests(res, nid, lambda r: self.states[r.node].digests[r.port])
            st.key = node_key(cls, res.params[nid], digests, nid)
            entry = self._lookup(st) if cls.pure else None
            if entry is not None:
                st.status, st.hit, st.entry = "hit", True, entry.without_values()
                st.digests, st.types, st.metrics = dict(entry.digests), dict(entry.types), dict(entry.metrics)
                st.values = entry.values
                st.wall_s = time.perf_counter() - t0
                st.compute_s = float(entry.wall_s or 0.0)
                self.events.emit("node_finished", i=i, n=self._n, node=nid, type=cls.type_id, status="hit",
                                 wall_s=st.wall_s)
                self._node_warnings(st)
            else:
                st.status = "miss" if cls.pure else "impure"
                if self.store is None:
                    st.notes.append("cache disabled")
                try:
                    self._compute(st, i)
                except BaseException:
                    st.status = "failed"
                    raise
            for up in res.graph.upstream(nid):
                consumers[up] -= 1
                if consumers[up] == 0 and up not in self._keep:
                    self.states[up].values = None
        return self.states
