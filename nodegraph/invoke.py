"""Calling one node's ``run``: context, output checks, digests, and error translation.

Used by every executor (in-process, process pool, Dask workers)."""
from __future__ import annotations

import os
import tempfile
import time
import traceback
from contextvars import ContextVar

from .errors import InternalNodeError, NodeError, UserError
from .node import Context, Node
from .types import get_type

#: where tracebacks of internal errors go: the run's output folder (set by ``nodegraph.run`` while it runs)
TRACEBACK_DIR: ContextVar[str | None] = ContextVar("nodegraph_traceback_dir", default=None)


def write_traceback(node: str, text: str, directory: str | os.PathLike | None = None) -> str | None:
    """Write ``text`` to ``traceback-<node>-<time>.txt`` in ``directory``, else in the running graph's output
    folder (beside its report), else (no output folder: the Python API without ``out_dir``, a sweep worker)
    in ``<system temp>/nodegraph-tracebacks``. Returns the path, or None if nothing could be written."""
    safe = "".join(c if c.isalnum() or c in "._-" else "_" for c in str(node))[:60] or "node"
    candidates = [directory, TRACEBACK_DIR.get(), os.path.join(tempfile.gettempdir(), "nodegraph-tracebacks")]
    for d in candidates:
        if d is None:
            continue
        try:
            os.makedirs(d, exist_ok=True)
            fd, path = tempfile.mkstemp(prefix=f"traceback-{safe}-{time.strftime('%Y%m%d-%H%M%S')}-",
                                        suffix=".txt", dir=d)
            with os.fdopen(fd, "w", encoding="utf-8", errors="backslashreplace") as f:
                f.write(text)
            return path
        except OSError:
            continue
    return None


def check_outputs(node_cls: type[Node], outputs: dict, node_id: str) -> None:
    """RuntimeError unless ``outputs`` holds every declared output, each of its declared port type."""
    missing = set(node_cls.outputs) - set(outputs)
    if missing:
        raise RuntimeError(f"node {node_id!r} ({node_cls.type_id}) did not return outputs {sorted(missing)}")
    for name, port in node_cls.outputs.items():
        try:
            get_type(port.type).check(outputs[name])
        except TypeError as e:
            raise RuntimeError(f"node {node_id!r} ({node_cls.type_id}) output {name!r}: {e}") from None


def invoke(cls: type[Node], node_id: str, params: dict, inputs: dict, on_progress=None,
           cancel_event=None) -> tuple[dict, dict, float]:
    """Run a node; returns (values, metrics, wall_s). NodeError/Cancelled get the node id and a JSON
    pointer; any other exception becomes InternalNodeError with the traceback written to a file."""
    ctx = Context(node_id, on_progress=on_progress, cancel_event=cancel_event)
    t0 = time.perf_counter()
    try:
        ctx.check_cancelled()
        result = cls.call_run(ctx, inputs, params)
        if not (isinstance(result, tuple) and len(result) == 2 and isinstance(result[0], dict)):
            raise RuntimeError(f"run() must return (outputs: dict, metrics: dict), got {type(result).__name__}")
        outputs, metrics = result
        if metrics is None:
            metrics = {}
        if not isinstance(metrics, dict):
            raise RuntimeError(f"metrics must be a dict, got {type(metrics).__name__}")
        check_outputs(cls, outputs, node_id)
        outputs = {k: outputs[k] for k in cls.outputs}
        check_finite(cls, outputs)
        metrics = with_warnings(metrics, ctx.warnings)
    except NodeError as e:
        e.node = node_id
        if e.pointer is None:
            if e.param is not None:
                e.pointer = f"/nodes/{node_id}/params/{e.param}"
            elif e.input is not None:
                e.pointer = f"/nodes/{node_id}/inputs/{e.input}"
            else:
                e.pointer = f"/nodes/{node_id}"
        raise
    except UserError as e:  # Cancelled and other user errors from inside a node
        if e.node is None:
            e.node = node_id
        raise
    except Exception as e:
        text = traceback.format_exc()
        path = write_traceback(node_id, text)
        raise InternalNodeError(node_id, cls.type_id, f"{type(e).__name__}: {e}", path, text) from e
    return outputs, metrics, time.perf_counter() - t0


def check_finite(cls: type[Node], outputs: dict) -> None:
    """NodeError if an output holds NaN or infinite floats where the node did not declare them
    (``Node.allow_nonfinite``): an overflow upstream (forces of 1e308, say) must not pass as a result."""
    from .types import nonfinite

    allowed = tuple(cls.allow_nonfinite or ())

    def skip(place: str) -> bool:
        return place in allowed

    for port, value in outputs.items():
        bad = nonfinite(value, port, skip)
        if bad:
            place, count, size = bad[0]
            more = f" (and {len(bad) - 1} more place(s): {', '.join(b[0] for b in bad[1:4])})" if len(bad) > 1 else ""
            what = f"{count} of {size} values are" if size > 1 else "the value is"
            raise NodeError(f"output {place!r}: {what} NaN or infinite{more}; the inputs are probably out of the "
                            "range this node can compute in floating point (huge forces or lengths?)",
                            hint="check the magnitudes of the parameters and inputs")


def with_warnings(metrics: dict, warnings: list[str]) -> dict:
    """``metrics`` with the node's warnings (from ``ctx.warn`` and any ``metrics["warnings"]`` the node
    set itself) as one list of strings under ``"warnings"``; no key when there are none."""
    own = metrics.get("warnings") or []
    if isinstance(own, str):
        own = [own]
    merged = [str(w) for w in list(own) + list(warnings)]
    out = {k: v for k, v in metrics.items() if k != "warnings"}
    if merged:
        out["warnings"] = list(dict.fromkeys(merged))
    return out


def digests_of(cls: type[Node], values: dict, node_id: str) -> tuple[dict, dict]:
    """(types, digests) of a node's outputs. An output that cannot be digested is an internal error."""
    types, digests = {}, {}
    for port, spec in cls.outputs.items():
        t = get_type(spec.type)
        try:
            digests[port] = t.digest(values[port])
        except Exception as e:
            text = traceback.format_exc()
            raise InternalNodeError(node_id, cls.type_id, f"output {port!r} cannot be encoded: {e}",
                                    write_traceback(node_id, text), text) from e
        types[port] = t.name
    return types, digests
