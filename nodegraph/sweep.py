"""Parameter sweeps: run variants of a graph, sharing every node evaluation they have in common.

    nodegraph sweep GRAPH --grid opt.iterations=20,40 --grid h=0.5,0.25 [--samples N --seed S]

Variants are the cross product of the grids (or N random draws from them; ``NAME=lo:hi`` draws uniformly
from a range, integers if both ends are integers). Each variant's nodes become tasks identified by a recipe
key; equal recipes are one task, so shared upstream work runs once (and the digest-based cache key shares
even more on the worker: a result already in the cache is a hit). A failing variant is reported in the
table with its error and does not stop the others.
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import random
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .cache import Store, default_cache_dir
from .errors import UserError, ValidationErrors
from .events import Events, TerminalPrinter
from .executors import get_executor
from .overrides import parse_value
from .plan import map_inputs, needed_nodes, recipe_key, resolve_targets
from .registry import Registry, default_registry
from .report import check_output_folder, encode_output_file, report_json, versions, write_output_folder
from .tasks import TaskSpec, WorkerConfig


@dataclass
class Range:
    lo: float
    hi: float

    def draw(self, rng: random.Random):
        if isinstance(self.lo, int) and isinstance(self.hi, int):
            return rng.randint(self.lo, self.hi)
        return rng.uniform(float(self.lo), float(self.hi))


def parse_grid_values(text: str) -> list | Range:
    """``v1,v2,...`` (each JSON or a string; JSON lists allowed: ``[0,1],[2,3]``) or ``lo:hi``."""
    if ":" in text and text.count(":") == 1 and not text.strip().startswith(("[", "{", '"')):
        lo, hi = (parse_value(x.strip()) for x in text.split(":"))
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (lo, hi)):
            return Range(lo, hi)
    try:
        v = json.loads(f"[{text}]")
        if v:
            return v
    except ValueError:
        pass
    return [parse_value(x.strip()) for x in text.split(",") if x.strip() != ""]


def parse_grids(items: list[str] | None) -> dict[str, list | Range]:
    grid: dict[str, list | Range] = {}
    for item in items or []:
        name, eq, values = item.partition("=")
        if not eq or not name.strip() or not values.strip():
            raise UserError(f"--grid {item!r}: expected NAME=v1,v2,... or NAME=lo:hi")
        grid[name.strip()] = parse_grid_values(values)
    return grid


def make_variants(grid: dict[str, list | Range], samples: int | None = None, seed: int = 0) -> list[dict]:
    if not grid:
        return [{}]
    names = list(grid)
    if samples is None:
        ranges = [n for n in names if isinstance(grid[n], Range)]
        if ranges:
            raise UserError(f"--grid {ranges[0]}=lo:hi is a range: use it with --samples N")
        return [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]
    if samples < 1:
        raise UserError("--samples must be >= 1")
    rng = random.Random(seed)
    return [{n: (grid[n].draw(rng) if isinstance(grid[n], Range) else rng.choice(grid[n])) for n in names}
            for _ in range(samples)]


@dataclass
class Variant:
    index: int
    values: dict
    overrides: dict
    status: str = "pending"
    error: str | None = None
    error_node: str | None = None
    traceback: str | None = None
    tasks: dict = field(default_factory=dict)  # node id -> rkey
    targets: list = field(default_factory=list)


@dataclass
class SweepResult:
    columns: list[str]
    rows: list[dict]
    variants: list[Variant]
    evaluations: int  # node evaluations the variants need in total
    tasks: int  # distinct tasks actually scheduled
    hits: int  # tasks served by the cache
    report: dict
    out_dir: Path | None = None
    results: dict = field(default_factory=dict)

    @property
    def shared_evaluations(self) -> int:
        """Node evaluations shared instead of recomputed (variants x nodes - distinct tasks)."""
        return self.evaluations - self.tasks

    def table_csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.columns, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in self.rows:
            w.writerow({k: _csv_cell(r.get(k)) for k in self.columns})
        return buf.getvalue()


def _csv_cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, (dict, list, bool)):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v)
    return v


def build_tasks(graph, variants: list[Variant], base: dict, targets, registry: Registry):
    from .api import load_graph, prepare

    g = load_graph(graph)
    tasks: dict[str, TaskSpec] = {}
    order: list[str] = []
    evaluations = 0
    for v in variants:
        try:
            res = prepare(g, {**base, **v.overrides}, registry)
            tg = resolve_targets(res, targets)
        except (ValidationErrors, UserError) as e:
            v.status, v.error = "invalid", str(e).replace("\n", "; ")
            continue
        v.targets = tg
        memo: dict[str, str] = {}
        try:
            for nid in needed_nodes(res, tg):
                rk = recipe_key(res, nid, memo)
                v.tasks[nid] = rk
                evaluations += 1
                if rk in tasks:
                    continue
                cls = res.classes[nid]
                # map_inputs calls the lambdas at once, with this iteration's memo
                inputs = map_inputs(res, nid, lambda ref: ("link", memo[ref.node], ref.port),  # noqa: B023
                                    lambda value, spec, port: ("value", spec.type, value))
                tasks[rk] = TaskSpec(rk, nid, cls.type_id, cls.version, dict(res.params[nid]), inputs, bool(cls.pure))
                order.append(rk)
        except UserError as e:
            v.status, v.error = "invalid", str(e)
            v.tasks = {}
    return tasks, order, evaluations


def sweep(graph: Any, grid: dict[str, list], *, samples: int | None = None, seed: int = 0,
          overrides: dict | None = None, targets: list[str] | None = None, metrics: list[str] | None = None,
          executor: str = "pool", workers: int | None = None, scheduler: str | None = None,
          cache_dir=None, use_cache: bool = True, out_dir=None, registry: Registry | None = None,
          events: Events | None = None, quiet: bool = True, cancel_event: threading.Event | None = None,
          dask_processes: bool = True, force: bool = False) -> SweepResult:
    """Run the variants of ``graph`` given by ``grid`` ({"NODE.PARAM" | "graph_param": [values] | Range}).

    Returns a SweepResult whose ``rows`` (one per variant) hold the variant's values, ``status``, ``error``
    and the chosen metrics (``"node.key"`` columns; default: every metric of the target nodes)."""
    from .api import load_graph

    t0 = time.perf_counter()
    if out_dir is not None:
        check_output_folder(out_dir, force)
    registry = registry or default_registry()
    g = load_graph(graph)
    base = dict(overrides or {})
    variants = [Variant(i, vals, dict(vals)) for i, vals in enumerate(make_variants(grid, samples, seed))]
    tasks, order, evaluations = build_tasks(g, variants, base, targets, registry)
    if events is None:
        events = Events(TerminalPrinter(quiet=quiet))
    tmp = None
    if use_cache:
        cdir = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    else:  # the workers still exchange values through a cache directory: a private one
        tmp = tempfile.TemporaryDirectory(prefix="nodegraph-sweep-")
        cdir = Path(tmp.name)
    cfg = WorkerConfig(str(cdir.resolve()), tuple(registry.explicit_modules), registry._discover)
    try:
        run_tasks = get_executor(executor)
        events.emit("run_started", n=len(order), graph=g.name)
        results = run_tasks(tasks, order, cfg, events=events, cancel_event=cancel_event, workers=workers,
                            scheduler=scheduler, processes=dask_processes) if order else {}
        hits = sum(r.hit for r in results.values())
        for v in variants:
            if v.status == "invalid":
                continue
            failed = [results[rk] for rk in v.tasks.values() if not results[rk].ok]
            if failed:
                v.status, v.error, v.error_node = "failed", failed[0].error, failed[0].error_node
                v.traceback = failed[0].traceback
            else:
                v.status = "ok"
        columns, rows = make_table(variants, grid, results, tasks, metrics)
        report = {"format": "nodegraph-sweep-report", "format_version": 1, "graph": g.name,
                  "graph_hash": g.hash(), "executor": executor,
                  "grid": {k: (v if isinstance(v, list) else [v.lo, v.hi]) for k, v in grid.items()},
                  "samples": samples, "seed": seed, "overrides": base, "variants": len(variants),
                  "evaluations": evaluations, "tasks": len(order), "cache_hits": hits,
                  "shared_evaluations": evaluations - len(order), "wall_s": time.perf_counter() - t0,
                  "cache_dir": str(cdir) if use_cache else None, "versions": versions()}
        result = SweepResult(columns, rows, variants, evaluations, len(order), hits, report, None, results)
        if out_dir is not None:
            result.out_dir = write_sweep_folder(out_dir, result, Store.open(cdir), force=force)
        events.emit("run_finished", status=f"sweep of {len(variants)} variant(s) "
                    f"({sum(v.status == 'ok' for v in variants)} ok)", wall_s=report["wall_s"],
                    out_dir=str(result.out_dir) if result.out_dir else None)
        return result
    finally:
        if tmp is not None:
            tmp.cleanup()


def make_table(variants, grid, results, tasks, metrics):
    names = list(grid)
    cols: list[str] = ["variant"] + names + ["status", "error"]
    metric_cols: list[str] = []
    if metrics:
        metric_cols = list(metrics)
    else:
        for v in variants:
            for t in v.targets:
                rk = v.tasks.get(t.ref.node)
                if rk and results.get(rk) is not None and results[rk].ok:
                    for k in results[rk].metrics:
                        c = f"{t.ref.node}.{k}"
                        if c not in metric_cols:
                            metric_cols.append(c)
    rows = []
    for v in variants:
        row = {"variant": v.index, **{n: v.values.get(n) for n in names}, "status": v.status, "error": v.error}
        for c in metric_cols:
            nid, _, key = c.partition(".")
            rk = v.tasks.get(nid)
            r = results.get(rk) if rk else None
            row[c] = r.metrics.get(key) if (r is not None and r.ok) else None
        rows.append(row)
    return cols + metric_cols, rows


def write_sweep_folder(out_dir, result: SweepResult, store: Store, force: bool = False) -> Path:
    files: dict[str, bytes] = {}
    files["table.csv"] = result.table_csv().encode()
    files["table.json"] = (json.dumps({"columns": result.columns, "rows": result.rows}, indent=2,
                                      default=str) + "\n").encode()
    variants_meta = []
    for v in result.variants:
        d = f"variants/{v.index:03d}"
        vm = {"variant": v.index, "values": v.values, "status": v.status, "error": v.error,
              "error_node": v.error_node, "traceback": v.traceback, "outputs": {},
              "nodes": {n: {"task": rk, "key": result.results[rk].key, "cache": "hit" if result.results[rk].hit
                            else "miss", "metrics": result.results[rk].metrics}
                        for n, rk in v.tasks.items() if rk in result.results}}
        if v.status in ("ok", "failed") and store is not None:
            for t in v.targets:
                r = result.results[v.tasks[t.ref.node]]
                if not r.ok:
                    continue
                entry = store.lookup(r.key)
                if entry is None:
                    continue
                value = store.load(entry)[t.ref.port]
                name, data = encode_output_file(t.name, r.types[t.ref.port], value)
                files[f"{d}/{name}"] = data
                vm["outputs"][t.name] = {"from": str(t.ref), "file": f"{d}/{name}", "digest": r.digests[t.ref.port]}
        files[f"{d}/variant.json"] = (json.dumps(vm, indent=2, default=str) + "\n").encode()
        variants_meta.append(vm)
    files["report.json"] = report_json(dict(result.report, variants_detail=variants_meta))
    return write_output_folder(out_dir, files, force=force)
