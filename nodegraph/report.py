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
from .types import canonical_json, get_type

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
        return f"{name}.json", (json.dumps(json_safe(value), indent=2, sort_keys=True, allow_nan=False) + "\n").encode()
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


#: the file that marks a folder as written by nodegraph; it lists the files the run wrote
MARKER = ".nodegraph-output.json"
#: files nodegraph writes into an output folder besides those listed in the marker
_OWN_PATTERNS = ("report.failed.json", "traceback-*.txt", MARKER)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def _recover(out: Path) -> None:
    """If a previous swap was interrupted between its two renames, put the old folder back."""
    if out.exists() or out.is_symlink():
        return
    olds = sorted(out.parent.glob(f".{out.name}.old-*"), key=lambda p: p.stat().st_mtime)
    if olds:
        try:
            os.replace(olds[-1], out)
        except OSError:
            pass


def clean_stale_siblings(out: Path) -> None:
    """Remove ``.<name>.staging-PID-*`` and ``.<name>.old-PID-*`` folders of runs that are no longer alive
    (an interrupted run leaves them next to its output folder)."""
    for kind in ("staging", "old"):
        for p in out.parent.glob(f".{out.name}.{kind}-*"):
            try:
                pid = int(p.name.rsplit(f".{kind}-", 1)[1].split("-", 1)[0])
            except (IndexError, ValueError):
                continue
            if pid != os.getpid() and not _pid_alive(pid) and (kind == "staging" or out.exists()):
                shutil.rmtree(p, ignore_errors=True)


def _read_marker(out: Path) -> dict | None:
    try:
        doc = json.loads((out / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != "nodegraph-output":
        return None
    files = doc.get("files")
    doc["files"] = [f for f in files if isinstance(f, str)] if isinstance(files, list) else []
    return doc


def _legacy_marker(out: Path) -> dict | None:
    """A folder written before output folders had a marker: its report.json names its files."""
    try:
        rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(rep, dict):
        return None
    if rep.get("format") == "nodegraph-report":
        files = [o.get("file") for o in (rep.get("outputs") or {}).values() if isinstance(o, dict)]
        return {"files": ["report.json", "report.md"] + [f for f in files if isinstance(f, str)]}
    if rep.get("format") == "nodegraph-sweep-report":
        return {"files": ["report.json", "table.csv", "table.json", "variants"]}
    return None


def _is_own(name: str, listed: set) -> bool:
    import fnmatch

    return name in listed or any(fnmatch.fnmatchcase(name, pat) for pat in _OWN_PATTERNS)


def check_output_folder(out_dir: str | os.PathLike, force: bool = False) -> str:
    """May a run write into ``out_dir``? Returns "new", "empty", "owned" (written by nodegraph before, nothing
    else in it) or "forced" (``force``: a folder holding other files; only nodegraph's files get replaced).
    Raises UserError (exit 2) for a folder holding other files without ``force``, for a path that is an
    existing file (or a symbolic link), and for the working folder, an ancestor of it or the home folder."""
    from .errors import UserError

    given = Path(out_dir)
    out = given.absolute()
    real = Path(os.path.realpath(out))
    cwd = Path(os.path.realpath(os.getcwd()))
    home = Path(os.path.realpath(Path.home()))
    if real == cwd or real in cwd.parents or real == home or real == Path(real.anchor):
        raise UserError(f"--out {given}: refusing to write the outputs into the working folder, one of its "
                        "parents or the home folder (the folder is replaced as a whole)",
                        hint="give a folder of its own, e.g. --out out/NAME")
    if out.is_symlink():
        raise UserError(f"--out {given}: is a symbolic link; refusing to replace it", hint="give a real folder")
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {given}: is an existing file, not a folder; refusing to replace it",
                        hint="give a folder path")
    if not out.exists():
        return "new"
    try:
        names = [p.name for p in out.iterdir()]
    except OSError as e:
        raise UserError(f"--out {given}: cannot list the folder: {e}") from None
    if not names:
        return "empty"
    marker = _read_marker(out) or _legacy_marker(out)
    listed = {f.split("/", 1)[0] for f in marker["files"]} if marker is not None else set()
    foreign = [n for n in names if not _is_own(n, listed)]
    if not foreign:
        return "owned"
    if force:
        return "forced"
    shown = ", ".join(sorted(foreign)[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
    what = ("holds files nodegraph did not write" if marker is not None
            else "is not empty and was not written by nodegraph")
    raise UserError(f"--out {given}: the folder {what} ({shown}); refusing to replace it",
                    hint="choose a new or empty folder, or pass --force to replace only nodegraph's own files there")


def _marker_bytes(files) -> bytes:
    doc = {"format": "nodegraph-output", "format_version": 1, "files": sorted(files)}
    return (json.dumps(doc, indent=1) + "\n").encode()


def write_output_folder(out_dir: str | os.PathLike, files: dict[str, bytes], force: bool = False) -> Path:
    """Write ``files`` (name -> bytes) as the new content of ``out_dir``.

    A new, empty or nodegraph-owned folder (see :func:`check_output_folder`) is replaced atomically by a
    staging folder. A folder holding other files is refused, or with ``force`` updated in place: each of
    nodegraph's files written atomically, nodegraph's files of the previous run that are no longer produced
    removed, every other file left alone."""
    state = check_output_folder(out_dir, force)
    out = Path(out_dir).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    _recover(out)
    clean_stale_siblings(out)
    if state == "forced":
        return _update_in_place(out, files)
    files = dict(files)
    files[MARKER] = _marker_bytes(files)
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
                    if check_output_folder(out, force) == "forced":  # someone added files meanwhile
                        return _update_in_place(out, {k: v for k, v in files.items() if k != MARKER})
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


def _update_in_place(out: Path, files: dict[str, bytes]) -> Path:
    old = _read_marker(out)
    for name, data in files.items():
        target = out / name
        if target.is_symlink() or (target.exists() and not target.is_file()):
            from .errors import UserError

            raise UserError(f"--out {out}: {name} there is not a regular file; refusing to replace it")
        atomic_write_bytes(target, data)
    for name in (old["files"] if old else []):
        if name in files or ".." in Path(name).parts or Path(name).is_absolute():
            continue
        try:
            os.unlink(out / name)
        except OSError:
            pass
    atomic_write_bytes(out / MARKER, _marker_bytes(files))
    return out


def write_failed_report(out_dir: str | os.PathLike, report: dict) -> Path:
    """A failed run leaves the previous outputs alone and writes only ``report.failed.json``."""
    out = Path(out_dir)
    p = out / "report.failed.json"
    atomic_write_bytes(p, report_json(report))
    return p


def json_safe(v: Any) -> Any:
    """``v`` as strict JSON data: non-finite floats (and the cache's ``{"__float__": "nan"}`` form of them)
    become None, numpy scalars and arrays plain numbers and lists, other objects their ``str``."""
    if isinstance(v, dict):
        if set(v) == {"__float__"}:
            return None
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, np.ndarray):
        return json_safe(v.tolist())
    if isinstance(v, np.generic):
        return json_safe(v.item())
    if isinstance(v, float):
        return v if np.isfinite(v) else None
    if v is None or isinstance(v, (bool, int, str)):
        return v
    return str(v)


def report_json(report: dict) -> bytes:
    """report.json bytes: strict JSON (``NaN``/``Infinity`` written as null, which JSON.parse accepts)."""
    return (json.dumps(json_safe(report), indent=2, allow_nan=False) + "\n").encode()
