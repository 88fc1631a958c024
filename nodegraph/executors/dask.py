"""Dask distributed executor.

One ``client.submit`` per node evaluation, with the engine's own key ``"<node id>-<recipe key>"`` as the
task key (Dask's ``tokenize`` is not stable across processes) and ``pure=False``. Upstream *futures* are
passed as arguments so Dask orders the tasks; they carry only small TaskResults: the values go through
the cache directory, which every worker must share. Progress comes from ``as_completed``; cancelling
(Ctrl-C or ``cancel_event``) calls ``client.cancel`` on the outstanding futures.
"""
from __future__ import annotations

from ..errors import Cancelled, UserError
from ..tasks import TaskResult, TaskSpec, WorkerConfig, execute_task
from .local import _emit_done


def _run_on_worker(spec: TaskSpec, upstream: dict, cfg: WorkerConfig) -> TaskResult:
    return execute_task(spec, upstream, cfg)


def run_dask(tasks: dict[str, TaskSpec], order: list[str], cfg: WorkerConfig, events=None, cancel_event=None,
             workers: int | None = None, scheduler: str | None = None, processes: bool = True,
             timeout: float | None = None, **_) -> dict[str, TaskResult]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as e:  # pragma: no cover
        raise UserError(f"the dask executor needs dask[distributed]: {e}") from None
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout=timeout or 30)
    else:
        cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1, processes=processes,
                               dashboard_address=None)
        client = Client(cluster)
    futures = {}
    try:
        for rk in order:
            spec = tasks[rk]
            futures[rk] = client.submit(_run_on_worker, spec, {d: futures[d] for d in spec.deps}, cfg,
                                        key=spec.dask_key, pure=False)
        results: dict[str, TaskResult] = {}
        by_key = {f.key: rk for rk, f in futures.items()}
        for i, fut in enumerate(as_completed(list(futures.values())), 1):
            if cancel_event is not None and cancel_event.is_set():
                raise Cancelled("sweep cancelled")
            rk = by_key[fut.key]
            try:
                results[rk] = fut.result()
            except Exception as e:  # KilledWorker, a dependency that erred, ...
                results[rk] = TaskResult(rk, tasks[rk].node, error=f"dask task {fut.key} failed: "
                                         f"{type(e).__name__}: {e}", error_node=tasks[rk].node)
            _emit_done(events, results[rk], tasks[rk], i, len(order))
        return results
    except BaseException:
        client.cancel(list(futures.values()))
        raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
