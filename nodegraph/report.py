"""report.json / report.md, and writing a run's outputs into the output folder atomically.

Outputs are written into a staging folder next to the output folder, which then replaces it in one
rename: an interrupted or failed run leaves the previous outputs intact.
"""
from __future__ import annotations

import json
import os
import platform
import shutil
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from .cache import atomic_write_bytes
from .types import _to_jsonable, canonical_json, get_type

MAIN_DEPENDENCIES = ("numpy", "scipy", "jsonschema")


def _declared_dependencies() -> tuple[str, ...]:
    """Names of the nodegraph distribution's declared (non-optional) dependencies."""
    import re
    from importlib.metadata import requires

    try:
        reqs = requires("nodegraph") or []
    except PackageNotFoundError:
        return ()
    names = []
    for r in reqs:
        if "extra ==" in r:
            continue
        m = re.match(r"[A-Za-z0-9_.\-]+", r.strip())
        if m:
            names.append(m.group(0))
    return tuple(names)


_VERSIONS: dict | None = None


def versions(extra: tuple[str, ...] = ()) -> dict:
    """Versions of Python, nodegraph and its main (declared) dependencies."""
    global _VERSIONS
    if _VERSIONS is not None and not extra:
        return dict(_VERSIONS)
    out = {"python": platform.python_version()}
    names = ("nodegraph",) + MAIN_DEPENDENCIES + _declared_dependencies() + tuple(extra)
    for name in dict.fromkeys(names):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    if not extra:
        _VERSIONS = dict(out)
    return out


def _safe_name(name: str) -> str:
    base = os.path.basename(str(name).replace("\\", "/"))
    base = "".join(c if (c.isalnum() or c in "._-") else "_" for c in base).lstrip(".")
    return base or "output"


def encode_output_file(name: str, type_name: str, value: Any) -> tuple[str, bytes]:
    """(file name, bytes) of one output value: File -> its own name; json kinds -> .json; else .npz."""

    t = get_type(type_name)
    if t.name == "File":
        data = value["data"]
        return _safe_name(value.get("name") or name), np.asarray(data, dtype=np.uint8).tobytes()
    if t.kind == "json":
        return f"{name}.json", (json.dumps(_to_jsonable(value), indent=2, sort_keys=True) + "\n").encode()
    arrays, meta = t.encode(value)
    from .cache import npz_bytes

    extra = {"__type__": np.array(t.name), "__meta__": np.array(canonical_json(meta))}
    return f"{name}.npz", npz_bytes({**arrays, **extra})


def render_markdown(report: dict) -> str:
    lines = [f"# Run of graph `{report['graph']}`", "",
             f"- status: **{report['status']}**, wall time {report['wall_s']:.3f} s",
             f"- graph hash: `{report['graph_hash'][:16]}`",
             f"- overrides: `{json.dumps(report.get('overrides') or {})}`", ""]
    if report.get("error"):
        lines += [f"**error**: {report['error'].get('message')}", ""]
    if report.get("warnings"):
        lines += [f"**{len(report['warnings'])} warning(s)** (listed at the end): "
                  f"{report['warnings'][0]}", ""]
    if report.get("summary"):
        lines += ["| summary | value |", "|---|---|"]
        lines += [f"| {k} | {_short(v) if v is not None else 'n/a'} |" for k, v in report["summary"].items()]
        lines.append("")
    lines += ["| node | type | cache | time (s) | metrics |", "|---|---|---|---|---|"]
    for nid, n in report["nodes"].items():
        m = ", ".join(f"{k}={_short(v)}" for k, v in (n.get("metrics") or {}).items())
        t = f"{n['wall_s']:.3f}"
        if n.get("hit") and n.get("compute_s"):
            t += f" (computed in {n['compute_s']:.3f})"
        lines.append(f"| {nid} | {n['type']} v{n['version']} | {n['cache']} | {t} | {m} |")
    if report.get("outputs"):
        lines += ["", "| output | from | file |", "|---|---|---|"]
        for name, o in report["outputs"].items():
            lines.append(f"| {name} | {o['from']} | {o.get('file') or ''} |")
    if report.get("warnings"):
        lines += ["", "Warnings:", ""] + [f"- {w}" for w in report["warnings"]]
    return "\n".join(lines) + "\n"


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    s = json.dumps(v) if not isinstance(v, str) else v
    return s if len(s) <= 40 else s[:37] + "..."


def _recover(out: Path) -> None:
    """If a previous swap was interrupted between its two renames, put the old folder back."""
    if out.exists():
        return
    olds = sorted(out.parent.glob(f".{out.name}.old-*"), key=lambda p: p.stat().st_mtime)
    if olds:
        try:
            os.replace(olds[-1], out)
        except OSError:
            pass


def write_output_folder(out_dir: str | os.PathLike, files: dict[str, bytes]) -> Path:
    """Write ``files`` (name -> bytes) as the new content of ``out_dir``, swapping it in atomically."""
    out = Path(out_dir).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    _recover(out)
    stamp = f"{os.getpid()}-{time.time_ns()}"
    staging = out.parent / f".{out.name}.staging-{stamp}"
    staging.mkdir()
    try:
        for name, data in files.items():
            (staging / name).parent.mkdir(parents=True, exist_ok=True)
            with open(staging / name, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        for attempt in range(20):
            old = out.parent / f".{out.name}.old-{stamp}-{attempt}"
            try:
                if out.exists():
                    os.replace(out, old)
                os.replace(staging, out)
                shutil.rmtree(old, ignore_errors=True)
                return out
            except OSError:
                if old.exists() and not out.exists():
                    try:
                        os.replace(old, out)
                    except OSError:
                        pass
                time.sleep(0.05 * (attempt + 1))
        raise OSError(f"could not replace output folder {out} (another run keeps writing it?)")
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)


def write_failed_report(out_dir: str | os.PathLike, report: dict) -> Path:
    """A failed run leaves the previous outputs alone and writes only ``report.failed.json``."""
    out = Path(out_dir)
    p = out / "report.failed.json"
    atomic_write_bytes(p, (json.dumps(report, indent=2, sort_keys=False, default=str) + "\n").encode())
    return p
