"""Local executors: serial (in process) and a process pool."""
from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from ..errors import Cancelled
from ..tasks import TaskResult, TaskSpec, WorkerConfig, execute_task


def _emit_done(events, res: TaskResult, spec: TaskSpec, i: int, n: int) -> None:
    if events is None:
        return
    status = "failed" if not res.ok else ("hit" if res.hit else ("miss" if spec.pure else "impure"))
    events.emit("node_finished", i=i, n=n, node=spec.node, type=spec.type_id, status=status, wall_s=res.wall_s)
    for w in res.warnings:
        events.emit("warning", message=w)


def run_serial(tasks: dict[str, TaskSpec], order: list[str], cfg: WorkerConfig, events=None, cancel_event=None,
               **_) -> dict[str, TaskResult]:
    results: dict[str, TaskResult] = {}
    for i, rk in enumerate(order, 1):
        if cancel_event is not None and cancel_event.is_set():
            raise Cancelled("sweep cancelled")
        spec = tasks[rk]
        results[rk] = execute_task(spec, {d: results[d] for d in spec.deps}, cfg, cancel_event)
        _emit_done(events, results[rk], spec, i, len(order))
    return results


def _context():
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else methods[0])


def run_pool(tasks: dict[str, TaskSpec], order: list[str], cfg: WorkerConfig, events=None, cancel_event=None,
             workers: int | None = None, **_) -> dict[str, TaskResult]:
    workers = workers or os.cpu_count() or 1
    results: dict[str, TaskResult] = {}
    waiting = {rk: set(tasks[rk].deps) for rk in order}
    running = {}
    done_count = 0
    with ProcessPoolExecutor(max_workers=workers, mp_context=_context()) as pool:
        try:
            while waiting or running:
                if cancel_event is not None and cancel_event.is_set():
                    for f in running:
                        f.cancel()
                    raise Cancelled("sweep cancelled")
                for rk in [rk for rk, deps in waiting.items() if not deps - results.keys()]:
                    spec = tasks[rk]
                    del waiting[rk]
                    fut = pool.submit(execute_task, spec, {d: results[d] for d in spec.deps}, cfg)
                    running[fut] = rk
                if not running:
                    raise RuntimeError("sweep scheduler stalled (dependency on an unknown task)")
                done, _ = wait(list(running), timeout=0.5, return_when=FIRST_COMPLETED)
                for fut in done:
                    rk = running.pop(fut)
                    try:
                        results[rk] = fut.result()
                    except Exception as e:  # the worker process died (BrokenProcessPool, ...)
                        results[rk] = TaskResult(rk, tasks[rk].node, error=f"worker failed running node "
                                                 f"{tasks[rk].node!r}: {type(e).__name__}: {e}",
                                                 error_node=tasks[rk].node)
                    done_count += 1
                    _emit_done(events, results[rk], tasks[rk], done_count, len(order))
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return results
