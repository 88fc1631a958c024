"""``nodegraph`` command line: nodes, validate, plan, run, view, sweep, serve, cache.

Exit codes: 0 ok; 1 internal error (a bug in a node or the engine; traceback written to a file, or shown
with --debug); 2 invalid graph / usage / user error; 3 a node reported a failure (NodeError); 4 the run
finished but a node warned and ``run --strict`` was given; 130 interrupted.
"""
from __future__ import annotations

import argparse
import difflib
import json
import os
import shutil
import sys
import traceback
from pathlib import Path

from .errors import InternalNodeError, UserError, ValidationErrors
from .overrides import parse_sets, parse_value  # noqa: F401  (parse_value: part of the module's interface)


def _print_errors(e: UserError) -> None:
    if isinstance(e, ValidationErrors):
        for err in e.errors:
            print(f"error: {err}", file=sys.stderr)
        print(f"{len(e.errors)} error(s)", file=sys.stderr)
    else:
        print(f"error: {e}", file=sys.stderr)


# -- commands ------------------------------------------------------------------------------------

def cmd_nodes(args) -> int:
    from .registry import default_registry

    reg = default_registry()
    if args.markdown:
        from .docgen import markdown_command

        return markdown_command(reg, args.type, args.out)
    types = reg.types()
    if args.type:
        cls = types.get(args.type)
        if cls is None:
            raise UserError(f"unknown node type {args.type!r}", hint=reg.suggest(args.type))
        _print_node_type(cls, as_json=args.json)
        return 0
    if args.json:
        print(json.dumps([dict(c.describe(), pure=bool(c.pure)) for c in types.values()], indent=2, default=str))
        return 0
    if not types:
        print("(no node types found; is a node library installed? entry-point group 'nodegraph.nodes')")
    width = max((len(t) for t in types), default=0)
    for t, cls in types.items():
        doc = (cls.doc or "").strip().splitlines()
        print(f"{t:<{width}}  v{cls.version}  {doc[0] if doc else ''}")
    for msg in reg.load_errors:
        print(f"warning: {msg}", file=sys.stderr)
    return 0


def _print_node_type(cls, as_json: bool) -> None:
    """``nodegraph nodes TYPE``: one node type's ports and parameters, as text or JSON."""
    d = cls.describe()
    d["pure"] = bool(cls.pure)
    d["module"] = cls.__module__
    if as_json:
        print(json.dumps(d, indent=2, default=str))
        return
    print(f"{d['type']}  (version {d['version']}{', impure' if not cls.pure else ''})")
    if d["doc"]:
        print(f"  {d['doc']}")
    for key in ("inputs", "outputs"):
        print(f"{key}:")
        if not d[key]:
            print("  (none)")
        for name, p in d[key].items():
            opt = "" if p.get("required", True) else " (optional)"
            print(f"  {name}: {p['type']}{opt}  {p['doc']}")
    print("params:")
    if not d["params"]:
        print("  (none)")
    for name, p in d["params"].items():
        print(f"  {name}: {_param_line(p)}  {p['doc']}")


def _param_line(p: dict) -> str:
    """A described parameter's type, default (or "required"), unit, range and choices, for ``nodes TYPE``."""
    extra = []
    if p.get("unit"):
        extra.append(f"unit {p['unit']}")
    if "min" in p or "max" in p:
        extra.append(f"range [{p.get('min', '-inf')}, {p.get('max', 'inf')}]")
    if "choices" in p:
        extra.append(f"choices {p['choices']}")
    default = "required" if p["required"] else f"default {json.dumps(p['default'])}"
    return f"{p['type']}, {default}{', ' + ', '.join(extra) if extra else ''}"


def cmd_validate(args) -> int:
    from .api import validate_graph

    errors = validate_graph(args.graph, overrides=parse_sets(args.set))
    if args.json:
        print(json.dumps({"valid": not errors, "errors": [e.as_dict() for e in errors]}, indent=2))
    if errors:
        if not args.json:
            _print_errors(ValidationErrors(errors))
        return 2
    if not args.json:
        print(f"{args.graph}: ok")
    return 0


def cmd_plan(args) -> int:
    from .api import plan

    rows = plan(args.graph, overrides=parse_sets(args.set), targets=args.target, cache_dir=args.cache_dir,
                use_cache=not args.no_cache)
    if args.json:
        print(json.dumps([r.__dict__ for r in rows], indent=2))
        return 0
    w = max((len(r.node) for r in rows), default=4)
    wt = max((len(r.type) for r in rows), default=4)
    for r in rows:
        print(f"{r.node:<{w}}  {r.type:<{wt}}  {r.action:<28}  {(r.key or '?')[:16]}")
    sys.stdout.flush()
    n = sum(r.action != "cached" for r in rows)
    print(f"{n} of {len(rows)} node(s) to compute", file=sys.stderr)
    return 0


def cmd_run(args) -> int:
    from .api import default_out_dir, load_graph, run

    if args.usd:
        check_usd_dest(Path(args.usd))
    g = load_graph(args.graph)
    out_dir = Path(args.out) if args.out else default_out_dir(g.name)
    result = run(g, overrides=parse_sets(args.set), targets=args.target, out_dir=out_dir, cache_dir=args.cache_dir,
                 use_cache=not args.no_cache, quiet=args.quiet, force=args.force)
    if args.usd:
        copy_usd(result, Path(args.usd))
    if getattr(args, "rhino_3dm", None):
        copy_3dm(result, Path(args.rhino_3dm))
    # each warning was printed on stderr as it came (events.TerminalPrinter), and is in the reports
    if args.strict and result.report.get("warnings"):
        return EXIT_WARNINGS
    return 0


#: exit code of ``run --strict`` when the run finished with warnings
EXIT_WARNINGS = 4


def check_usd_dest(dest: Path) -> None:
    """--usd must name a file (new, or an existing regular file to replace), checked before the run."""
    if dest.is_dir() or (dest.is_symlink() and not dest.exists()):
        raise UserError(f"--usd {dest}: is a folder (or a dangling link), not a file path",
                        hint="give the path of the .usda/.usdc/.usd file to write")
    if dest.exists() and not dest.is_file():
        raise UserError(f"--usd {dest}: exists and is not a regular file")


def copy_usd(result, dest: Path) -> Path:

    for name, o in result.report["outputs"].items():
        if o.get("type") != "File":
            continue
        v = result.outputs[name]
        fname = str(v.get("name", ""))
        if v.get("media_type") == "model/vnd.usd" or fname.lower().endswith((".usda", ".usdc", ".usd", ".usdz")):
            # USD tells text from binary by the extension: a .usda path must get a text layer, a .usdc path a
            # crate file (".usd" takes either)
            want, have = dest.suffix.lower(), Path(fname).suffix.lower()
            if want in (".usda", ".usdc", ".usdz") and have in (".usda", ".usdc", ".usdz") and want != have:
                raise UserError(f"--usd {dest}: the graph writes its scene as {fname} ({have}); the file would be "
                                f"mislabelled as {want}",
                                hint=f"ask for a {have} or .usd path, or set the export node's filename to *{want}")
            src = result.out_dir / o["file"] if result.out_dir else None
            dest.parent.mkdir(parents=True, exist_ok=True)
            check_usd_dest(dest)
            tmp = dest.with_name(f".{dest.name}.tmp-{os.getpid()}")
            try:
                if src is not None and src.exists():
                    shutil.copyfile(src, tmp)
                else:
                    import numpy as np

                    tmp.write_bytes(np.asarray(v["data"], dtype=np.uint8).tobytes())
                os.replace(tmp, dest)
            except OSError as e:
                raise UserError(f"--usd {dest}: cannot write the file: {e}") from None
            finally:
                if tmp.exists():
                    try:
                        os.unlink(tmp)
                    except OSError:
                        pass
            print(f"wrote {dest}", file=sys.stderr)
            return dest
    raise UserError("--usd: the graph produced no USD file output (a File with media_type model/vnd.usd or a "
                    ".usda/.usdc/.usd name)", hint="add a USD export node to the graph's outputs, or use --target")


def copy_3dm(result, dest: Path) -> Path:
    """Copy the graph's .3dm File output to ``dest``; provenance the export node did not get (graph name
    and hash "unknown") is filled in from the run's report."""
    for name, o in result.report["outputs"].items():
        v = result.outputs[name]
        if o.get("type") != "File" or not (v.get("media_type") == "model/vnd.3dm"
                                           or str(v.get("name", "")).lower().endswith(".3dm")):
            continue
        import numpy as np
        import rhino3dm

        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = dest.with_name(f".{dest.name}.tmp-{os.getpid()}")
        tmp.write_bytes(np.asarray(v["data"], dtype=np.uint8).tobytes())
        model = rhino3dm.File3dm.Read(str(tmp))
        if model is not None and model.Strings["graph_hash"] in ("", "unknown"):
            model.Strings["graph_hash"] = result.report["graph_hash"]
            if model.Strings["graph_name"] in ("", "unknown"):
                model.Strings["graph_name"] = str(result.report["graph"])
            model.Write(str(tmp), 8)
        os.replace(tmp, dest)
        print(f"wrote {dest}", file=sys.stderr)
        return dest
    raise UserError("--3dm: the graph produced no .3dm file output", hint="add an ExportRhino node to the graph's "
                    "outputs, or use --target")


_NOT_VIEWABLE = {"float", "int", "bool", "str", "json", "File"}


def cmd_view(args) -> int:
    from .api import prepare, run
    from .types import get_type

    viewer = _import_viewer()
    known = getattr(viewer, "RECORD_TYPES", None)

    def viewable(t: str) -> bool:
        return t in known if known else t not in _NOT_VIEWABLE

    overrides = parse_sets(args.set)
    res = prepare(args.graph, overrides)
    nid = _view_node(res, args.node, viewable)
    port = _view_port(res, nid, args.port, viewable)
    result = run(res.graph, overrides=overrides, targets=[f"{nid}.{port}"], out_dir=None, cache_dir=args.cache_dir,
                 use_cache=not args.no_cache, quiet=args.quiet)
    tname = get_type(res.classes[nid].outputs[port].type).name
    value = _with_companions(viewer, res, result, nid, result.node_outputs[nid][port], tname)
    try:
        paths = viewer.show(value, tname, title=f"{res.graph.name}: {nid}.{port}",
                            screenshot=args.screenshot, html=args.html)
    except getattr(viewer, "NoDisplayError", ()) as e:  # the machine, not a bug: no traceback
        raise UserError(str(e)) from None
    if paths:
        for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths):
            print(f"wrote {p}")
    return 0


def _import_viewer():
    """The ``viewer`` package, imported lazily (the engine never imports it otherwise); UserError if missing."""
    try:
        import viewer
    except ImportError as e:
        raise UserError(f"the viewer package is not available: {e}") from None
    if not hasattr(viewer, "show"):
        raise UserError(f"the imported viewer package ({list(getattr(viewer, '__path__', []))[:1]}) has no show(); "
                        "it was probably imported as an empty namespace package",
                        hint="reinstall the project in editable mode: .venv/bin/pip install -e . --no-deps")
    return viewer


def _view_node(res, nid: str | None, viewable) -> str:
    """``--node``, checked; without it the last node (in data-flow order) with a viewable output."""
    if nid is None:
        nid = next((cand for cand in reversed(res.order)
                    if any(viewable(p.type) for p in res.classes[cand].outputs.values())), None)
        if nid is None:
            raise UserError("no node of the graph produces a viewable output", hint="choose one with --node")
    if nid not in res.graph.nodes:
        c = difflib.get_close_matches(nid, list(res.graph.nodes), n=1)
        raise UserError(f"--node {nid}: no such node", hint=f"did you mean {c[0]!r}?" if c else None)
    return nid


def _view_port(res, nid: str, port: str | None, viewable) -> str:
    """``--port``, checked; without it node ``nid``'s first viewable named graph output, else its first viewable
    output, else its first output."""
    outs = res.classes[nid].outputs
    named = [r.port for r in res.graph.outputs.values() if r.node == nid and viewable(outs[r.port].type)]
    port = port or (named[0] if named else None) or \
        next((p for p, s in outs.items() if viewable(s.type)), next(iter(outs), None))
    if port not in outs:
        raise UserError(f"--port {port}: node {nid!r} has no such output", node=nid,
                        hint=f"outputs: {', '.join(outs)}")
    return port


def _with_companions(viewer, res, result, nid: str, value, tname: str):
    """Some records are drawn on others (sections and FEM results on their structure): for those, a bundle
    keyed by type name of ``value`` and the nearest upstream records of the types the viewer asks for."""
    companions = tuple(getattr(viewer, "COMPANIONS", {}).get(tname, ()))
    if not companions:
        return value
    bundle = {tname: value}
    for other in reversed(res.order):
        got = result.node_outputs.get(other) if other != nid else None
        for p, spec in (res.classes[other].outputs.items() if got else ()):
            if spec.type in companions and spec.type not in bundle and p in got:
                bundle[spec.type] = got[p]
    return bundle


def parse_size(text: str) -> int:
    """``--max-size``: bytes, or a number with a unit K, M, G, T (powers of 1024; KB/KiB/MB... alike)."""
    import re

    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([kKmMgGtT]?)(?:i?[bB])?\s*", text or "")
    if not m:
        raise UserError(f"--max-size {text[:40]!r}: expected a size such as 500M, 2G or 1073741824")
    return int(float(m.group(1)) * 1024 ** " KMGT".index((m.group(2) or " ").upper()))


def cmd_cache(args) -> int:
    from .cache import DiskStore

    store = DiskStore(args.cache_dir)
    if args.action != "prune" and (args.max_size is not None or args.older_than is not None):
        raise UserError("--max-size and --older-than go with `nodegraph cache prune`")
    if args.action == "prune":
        older = None
        if args.older_than is not None:
            if not (args.older_than >= 0 and args.older_than < 1e6):
                raise UserError(f"--older-than {args.older_than}: expected a number of days >= 0")
            older = args.older_than * 86400.0
        store.check_layout()
        info = store.prune(parse_size(args.max_size) if args.max_size is not None else None, older)
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            print(f"pruned {info['path']}: removed {info['removed_entries']} entries, {info['removed_blobs']} blobs, "
                  f"{info['removed_temp_files']} temporary files ({info['bytes_freed'] / 2**20:.1f} MiB); "
                  f"{info['entries']} entries, {info['bytes'] / 2**20:.1f} MiB left")
        return 0
    if args.action == "info":
        info = store.info()
    else:
        info = store.clear()
        info["cleared"] = True
    if args.json:
        print(json.dumps(info, indent=2))
    elif args.action == "info":
        print(f"cache: {info['path']}\nentries: {info['entries']}\nblobs: {info['blobs']}\n"
              f"size: {info['bytes'] / 2**20:.1f} MiB")
    else:
        print(f"cleared {info['path']}: {info['entries']} entries, {info['blobs']} blobs, "
              f"{info['bytes'] / 2**20:.1f} MiB")
    return 0


def cmd_serve(args) -> int:
    from .hops import serve

    return serve(args.graph, host=args.host, port=args.port, cache_dir=args.cache_dir, use_cache=not args.no_cache)


def cmd_sweep(args) -> int:
    """The ``nodegraph sweep`` command."""
    from .api import graph_slug, load_graph
    from .sweep import parse_grids, sweep

    grid = parse_grids(args.grid)
    if not grid:
        raise UserError("nodegraph sweep needs at least one --grid NAME=v1,v2,...")
    g = load_graph(args.graph)
    out_dir = Path(args.out) if args.out else Path("out") / f"{graph_slug(g.name)}-sweep"
    res = sweep(g, grid, samples=args.samples, seed=args.seed, overrides=parse_sets(args.set), targets=args.target,
                metrics=args.metric, executor=args.executor, workers=args.workers, scheduler=args.scheduler,
                cache_dir=args.cache_dir, use_cache=not args.no_cache, out_dir=out_dir, quiet=args.quiet,
                force=args.force)
    print(res.table_csv(), end="")
    print(f"{len(res.variants)} variant(s), {res.evaluations} node evaluations, {res.tasks} distinct, "
          f"{res.shared_evaluations} shared, {res.hits} cache hit(s); table in {res.out_dir}", file=sys.stderr)
    return 0 if all(v.status == "ok" for v in res.variants) else 3


# -- parser --------------------------------------------------------------------------------------

CACHE_DIR_HELP = "disk cache (default $NODEGRAPH_CACHE_DIR or ~/.cache/nodegraph)"

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nodegraph", description="Headless node-graph engine.")
    p.add_argument("--debug", action="store_true", help="show full tracebacks of internal errors")
    from . import __version__

    p.add_argument("--version", action="version", version=f"nodegraph {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def graph_opts(sp, targets=True, cache=True):
        sp.add_argument("graph", metavar="GRAPH", help="graph file (JSON)")
        sp.add_argument("--set", action="append", metavar="NAME=VALUE",
                        help="override a graph parameter (NAME=VALUE) or a node parameter (NODE.PARAM=VALUE); "
                             "VALUE is parsed as JSON, else taken as a string. Repeatable.")
        if targets:
            sp.add_argument("--target", action="append", metavar="NODE.PORT",
                            help="compute only this output (a named output or NODE.PORT). Repeatable.")
        if cache:
            sp.add_argument("--cache-dir", metavar="DIR", help=CACHE_DIR_HELP)
            sp.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")

    sp = sub.add_parser("nodes", help="list the node catalogue, or show one node type")
    sp.add_argument("type", nargs="?", metavar="TYPE")
    sp.add_argument("--json", action="store_true")
    sp.add_argument("--markdown", action="store_true",
                    help="the node reference as Markdown: one page per node type and README.md (with TYPE: that page)")
    sp.add_argument("--out", metavar="DIR", help="with --markdown: folder of the pages (default docs/nodes)")
    sp.set_defaults(func=cmd_nodes)

    sp = sub.add_parser("validate", help="check a graph without running it (exit 2 if invalid)")
    graph_opts(sp, targets=False, cache=False)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_validate)

    sp = sub.add_parser("plan", help="show what a run would compute and what is cached")
    graph_opts(sp)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_plan)

    sp = sub.add_parser("run", help="run a graph")
    graph_opts(sp)
    sp.add_argument("--out", metavar="DIR", help="output folder (default out/<graph name>/)")
    sp.add_argument("--usd", metavar="PATH", help="after the run, copy the graph's USD file output to PATH")
    sp.add_argument("--3dm", dest="rhino_3dm", metavar="PATH",
                    help="after the run, copy the graph's Rhino .3dm file output (ExportRhino) to PATH")
    sp.add_argument("--force", action="store_true",
                    help="write into an --out folder that holds files nodegraph did not write (only nodegraph's "
                         "own files there are replaced)")
    sp.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")
    sp.add_argument("--strict", action="store_true",
                    help=f"exit {EXIT_WARNINGS} if any node warned (an optimizer that did not converge, a check that "
                         "failed)")
    sp.set_defaults(func=cmd_run)

    sp = sub.add_parser("view", help="run what is needed and show one node output in the viewer")
    graph_opts(sp, targets=False)
    sp.add_argument("--node", metavar="NODE")
    sp.add_argument("--port", metavar="PORT")
    sp.add_argument("--screenshot", metavar="FILE.png")
    sp.add_argument("--html", metavar="FILE.html")
    sp.add_argument("--quiet", "-q", action="store_true")
    sp.set_defaults(func=cmd_view)

    sp = sub.add_parser("cache", help="inspect, prune or clear the disk cache")
    sp.add_argument("action", choices=["info", "prune", "clear"])
    sp.add_argument("--cache-dir", metavar="DIR")
    sp.add_argument("--max-size", metavar="SIZE",
                    help="prune: remove least recently used entries until the cache is at most SIZE (500M, 2G)")
    sp.add_argument("--older-than", type=float, metavar="DAYS", help="prune: remove entries unused for DAYS days")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_cache)

    sp = sub.add_parser("serve", help="serve graphs as Grasshopper Hops components (localhost by default)")
    sp.add_argument("graph", nargs="+", metavar="GRAPH", help="graph files (JSON), one component each")
    sp.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    sp.add_argument("--port", type=int, default=5000, help="TCP port (default 5000)")
    sp.add_argument("--cache-dir", metavar="DIR", help=CACHE_DIR_HELP)
    sp.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    sp.set_defaults(func=cmd_serve)

    sp = sub.add_parser("sweep", help="run parameter variants, sharing common upstream results")
    graph_opts(sp, targets=True)
    sp.add_argument("--grid", action="append", metavar="NAME=v1,v2,...",
                    help="values of a node parameter (NODE.PARAM) or graph parameter; lo:hi is a range for "
                         "--samples. Repeatable (the grid is the cross product).")
    sp.add_argument("--samples", type=int, metavar="N", help="draw N random variants instead of the full grid")
    sp.add_argument("--seed", type=int, default=0, metavar="S", help="random seed for --samples (default 0)")
    sp.add_argument("--metric", action="append", metavar="NODE.KEY",
                    help="table column (default: all metrics of the nodes producing the targets)")
    sp.add_argument("--executor", choices=["serial", "pool", "dask"], default="pool")
    sp.add_argument("--workers", type=int, metavar="N", help="worker processes (pool, LocalCluster)")
    sp.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler address (default: a LocalCluster)")
    sp.add_argument("--out", metavar="DIR", help="output folder (default out/<graph name>-sweep/)")
    sp.add_argument("--force", action="store_true",
                    help="write into an --out folder that holds files nodegraph did not write (only nodegraph's "
                         "own files there are replaced)")
    sp.add_argument("--quiet", "-q", action="store_true")
    sp.set_defaults(func=cmd_sweep)
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM: stops a run like SIGINT does (outputs and cache stay consistent: every file is renamed into
    place whole)."""


#: exit code after SIGTERM (128 + 15)
EXIT_TERMINATED = 143

_WATCHDOG = r"""
import os, signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
parent, grace = int(sys.argv[1]), float(sys.argv[2])
def alive():
    try:
        os.kill(parent, 0)
    except OSError:
        return False
    return os.getppid() == parent
while True:
    b = os.read(0, 64)
    if not b:
        sys.exit(0)
    if signal.SIGTERM in b:
        t = time.monotonic() + grace
        while time.monotonic() < t:
            if not alive():
                sys.exit(0)
            time.sleep(0.05)
        if alive():
            os.kill(parent, signal.SIGKILL)
        sys.exit(0)
"""


def install_sigterm(watchdog: bool) -> None:
    """SIGTERM raises :class:`Terminated` (a KeyboardInterrupt) in the main thread; a second SIGTERM kills at
    once. Python runs signal handlers between bytecodes only, so a long C call holding the GIL (a sparse
    factorization, say) would delay it: with ``watchdog``, a tiny helper process (fed by the signal wakeup fd,
    which is written by the C-level handler at once) kills this process with SIGKILL if it is still alive
    $NODEGRAPH_TERM_GRACE_S (default 2) seconds after the SIGTERM. Files are always renamed into place whole,
    so even then the cache and the output folder stay consistent."""
    import signal

    def on_term(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        raise Terminated()

    try:
        signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not the main thread (an embedding application)
        return
    if not watchdog or os.environ.get("NODEGRAPH_TERM_GRACE_S") == "off":
        return
    try:
        grace = float(os.environ.get("NODEGRAPH_TERM_GRACE_S", "2"))
        import subprocess

        r, w = os.pipe()
        os.set_blocking(w, False)
        subprocess.Popen([sys.executable, "-I", "-S", "-c", _WATCHDOG, str(os.getpid()), str(grace)], stdin=r,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        os.close(r)
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except (OSError, ValueError):
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command in ("run", "view", "sweep") and argv is None:  # a process of its own, not a test calling main
        install_sigterm(watchdog=args.command != "sweep")
    if not args.debug:
        import warnings

        warnings.showwarning = lambda message, category, *a, **k: print(f"warning: {message}", file=sys.stderr)
    try:
        return int(args.func(args) or 0)
    except UserError as e:
        _print_errors(e)
        return e.exit_code
    except InternalNodeError as e:
        print(f"error: {e}", file=sys.stderr)
        if args.debug:
            print(e.traceback_text, file=sys.stderr)
        elif e.traceback_path:
            print(f"  the full traceback is in {e.traceback_path} (or rerun with --debug)", file=sys.stderr)
        return 1
    except Terminated:
        print("terminated", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as e:  # a bug in the engine
        from .invoke import write_traceback

        text = traceback.format_exc()
        if args.debug:
            print(text, file=sys.stderr)
        path = write_traceback("engine", text)
        print(f"internal error: {type(e).__name__}: {e}\n  the full traceback is in {path} (or rerun with --debug)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
