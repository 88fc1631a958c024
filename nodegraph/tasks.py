"""Node tasks for the sweep executors: one picklable task per distinct node evaluation.

A task is identified by its *recipe key* (node type, version, parameters, and the recipe keys of its
upstream tasks / the digests of graph-parameter inputs), known before anything runs, so variants that
share an upstream node share one task. On the worker, the task computes the engine's cache key from the
*digests* of its inputs, looks it up in the shared disk cache, and otherwise runs the node and stores its
result there: values travel between tasks only through the cache directory; futures carry small
:class:`TaskResult` records (key, digests, metrics, hit, error).
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from .cache import CorruptEntry, Entry, Store
from .errors import InternalNodeError, UserError
from .invoke import digests_of, invoke
from .plan import node_key, param_input_digest, param_input_value
from .registry import Registry


@dataclass(frozen=True)
class TaskSpec:
    rkey: str  # recipe key
    node: str  # node id (in the variants that use it)
    type_id: str
    version: int
    params: dict
    inputs: dict  # port -> None | ("link", upstream rkey, port) | ("value", port type, value)
    pure: bool = True

    @property
    def deps(self) -> list[str]:
        return sorted({v[1] for v in self.inputs.values() if v is not None and v[0] == "link"})

    @property
    def dask_key(self) -> str:
        return f"{self.node}-{self.rkey}"


@dataclass
class TaskResult:
    rkey: str
    node: str
    key: str | None = None
    hit: bool = False
    digests: dict = field(default_factory=dict)
    types: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    wall_s: float = 0.0
    error: str | None = None
    error_node: str | None = None
    traceback: str | None = None  # file holding the traceback of an internal error
    warnings: list = field(default_factory=list)
    pid: int = 0

    @property
    def ok(self) -> bool:
        return self.error is None


@dataclass(frozen=True)
class WorkerConfig:
    """What a worker needs to rebuild the catalogue and open the shared cache."""

    cache_dir: str
    modules: tuple = ()  # extra node modules to import (beyond entry points)
    discover: bool = True


_REGISTRIES: dict[tuple, Registry] = {}
_REG_LOCK = threading.Lock()


def worker_registry(cfg: WorkerConfig) -> Registry:
    k = (cfg.discover, cfg.modules)
    with _REG_LOCK:
        reg = _REGISTRIES.get(k)
        if reg is None:
            reg = Registry(discover=cfg.discover)
            for m in cfg.modules:
                reg.load_module(m)
            _REGISTRIES[k] = reg
        return reg


def execute_task(spec: TaskSpec, upstream: dict[str, TaskResult], cfg: WorkerConfig,
                 cancel_event=None) -> TaskResult:
    """Run one task (in any process). Never raises for node failures: they come back as ``error``."""
    out = TaskResult(spec.rkey, spec.node, pid=os.getpid())
    t0 = time.perf_counter()
    try:
        failed = [u for u in upstream.values() if u is not None and not u.ok]
        if failed:
            out.error, out.error_node = failed[0].error, failed[0].error_node
            return out
        reg = worker_registry(cfg)
        cls = reg.require(spec.type_id)
        if cls.version != spec.version:
            raise UserError(f"node type {spec.type_id} is version {cls.version} on this worker, "
                            f"{spec.version} on the client", node=spec.node)
        store = Store.open(cfg.cache_dir)
        digests = {}
        for port, src in spec.inputs.items():
            if src is None:
                digests[port] = None
            elif src[0] == "link":
                digests[port] = upstream[src[1]].digests[src[2]]
            else:
                digests[port] = param_input_digest(src[2], src[1], spec.node, port)
        out.key = node_key(cls, spec.params, digests, spec.node)
        if spec.pure:
            try:
                entry = store.lookup(out.key)
            except CorruptEntry as e:
                out.warnings.append(f"{e}; recomputing node {spec.node!r}")
                store.discard(out.key, e)
                entry = None
            if entry is not None:
                out.hit, out.digests = True, dict(entry.digests)
                out.types, out.metrics = dict(entry.types), dict(entry.metrics)
                return out
        inputs = {}
        for port, src in spec.inputs.items():
            if src is None:
                inputs[port] = None
            elif src[0] == "link":
                up = upstream[src[1]]
                entry = store.lookup(up.key)
                if entry is None:
                    raise UserError(f"the result of upstream node {up.node!r} is missing from the shared cache "
                                    f"{cfg.cache_dir} (is it shared with every worker?)", node=spec.node)
                inputs[port] = store.load(entry)[src[2]]
            else:
                inputs[port] = param_input_value(src[2], src[1])
        values, metrics, wall = invoke(cls, spec.node, spec.params, inputs, cancel_event=cancel_event)
        types, dg = digests_of(cls, values, spec.node)
        store.put(Entry(out.key, types, dg, metrics, wall, values),
                  info={"node": spec.node, "type": cls.type_id, "version": cls.version})
        out.digests, out.types, out.metrics = dg, types, metrics
    except UserError as e:
        out.error, out.error_node = str(e), getattr(e, "node", None) or spec.node
    except InternalNodeError as e:
        out.error, out.error_node, out.traceback = str(e), e.node, e.traceback_path
    except Exception as e:  # noqa: BLE001 - an engine or environment problem on the worker
        out.error, out.error_node = f"internal error in node {spec.node!r}: {type(e).__name__}: {e}", spec.node
    finally:
        out.wall_s = time.perf_counter() - t0
    return out


def task_key_env() -> dict[str, Any]:  # pragma: no cover - debugging aid
    return {"pid": os.getpid()}
