"""Run events and the terminal printer (stderr). Executors emit events; sinks print or collect them.

Event kinds (``event.kind``) and their fields:
  run_started(n, graph), node_started(i, n, node, type), node_finished(i, n, node, type, status, wall_s),
  node_progress(node, message, fields), warning(message), run_finished(status, wall_s)
"""
from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Event:
    kind: str
    data: dict = field(default_factory=dict)

    def __getattr__(self, k: str) -> Any:
        try:
            return self.data[k]
        except KeyError:
            raise AttributeError(k) from None


class Events:
    """Fan-out of events to sinks (callables taking an Event). Thread-safe."""

    def __init__(self, *sinks: Callable[[Event], None]):
        self.sinks = [s for s in sinks if s is not None]
        self._lock = threading.Lock()

    def emit(self, kind: str, **data: Any) -> None:
        ev = Event(kind, data)
        with self._lock:
            for s in self.sinks:
                s(ev)


class TerminalPrinter:
    """``[ 2/7] opt  FormStressOptimize  miss ... 1.23 s`` lines and rate-limited node progress."""

    def __init__(self, stream=None, quiet: bool = False, progress_interval: float = 0.5):
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.interval = progress_interval
        self._last: dict[str, float] = {}
        self._start: dict[str, float] = {}

    def _p(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def __call__(self, ev: Event) -> None:
        if ev.kind == "warning":
            self._p(f"warning: {ev.message}")
            return
        if self.quiet:
            return
        d = ev.data
        if ev.kind == "node_started":
            self._start[d["node"]] = time.monotonic()
            w = max(2, len(str(d["n"])))
            self._p(f"[{d['i']:>{w}}/{d['n']}] {d['node']}  {d['type']}  {d.get('status', 'miss')} ...")
        elif ev.kind == "node_finished":
            w = max(2, len(str(d["n"])))
            self._p(f"[{d['i']:>{w}}/{d['n']}] {d['node']}  {d['type']}  {d['status']}  {d['wall_s']:.2f} s")
        elif ev.kind == "node_progress":
            now = time.monotonic()
            node = d["node"]
            if now - self._last.get(node, 0.0) < self.interval:
                return
            self._last[node] = now
            el = now - self._start.get(node, now)
            fields = "  ".join(f"{k}={_fmt(v)}" for k, v in (d.get("fields") or {}).items())
            self._p(f"      {node}: {d['message']}  {fields}  ({el:.1f} s)".rstrip())
        elif ev.kind == "run_finished":
            where = f"; outputs in {d['out_dir']}" if d.get("out_dir") else ""
            self._p(f"{d['status']} in {d['wall_s']:.2f} s{where}")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


class Collector:
    """A sink that keeps every event (tests, the sweep executor)."""

    def __init__(self):
        self.events: list[Event] = []

    def __call__(self, ev: Event) -> None:
        self.events.append(ev)
