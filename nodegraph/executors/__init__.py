"""Executors run a set of :class:`~nodegraph.tasks.TaskSpec` (a DAG by recipe key) and return
``{rkey: TaskResult}``. All share :func:`nodegraph.tasks.execute_task`, so results are identical.

* ``serial``: in this process, topological order;
* ``pool``: a local process pool (default; ``workers`` = number of cores);
* ``dask``: Dask distributed, one task per node evaluation keyed ``"<node>-<recipe key>"``.
"""
from __future__ import annotations


def get_executor(name: str):
    if name == "serial":
        from .local import run_serial

        return run_serial
    if name == "pool":
        from .local import run_pool

        return run_pool
    if name == "dask":
        from .dask import run_dask

        return run_dask
    from ..errors import UserError

    raise UserError(f"unknown executor {name!r}", hint="use serial, pool or dask")
