"""``nodegraph serve``: graphs as Grasshopper Hops components, on the standard library's http.server.

Each graph file becomes one component at ``/<graph name>``:

* inputs: the graph parameters (Number, Integer, Boolean or Text; JSON text for array/json parameters),
  their unit, bounds and default in the description; plus ``boundary``, an optional closed polyline
  curve that replaces the polygon (x, y) and heights (z) of the graph's first BoundaryInput node;
* outputs: ``members`` (lines), ``panels`` (one mesh per panel), ``axial_force_kN`` (per member,
  tension positive) and one Number per entry of the graph's ``summary``.

The protocol is the one of McNeel's ghhops-server (Hops' Python server), implemented here because
ghhops-server 1.5.5 cannot be imported without werkzeug (its package imports its Flask middleware),
prints every input, cannot encode rhino3dm Lines and answers errors with a stack trace:

* ``GET /`` lists the components, ``GET /<name>`` describes one: ``{"Uri", "Name", "Nickname",
  "Description", "Category", "Subcategory", "Inputs", "Outputs"}``, each parameter ``{"Name",
  "Nickname", "Description", "ParamType", "ResultType", "AtLeast", "AtMost"[, "Default"]}``;
* ``POST /solve`` with ``{"pointer": "/<name>", "values": [{"ParamName": ..., "InnerTree": {"{0}":
  [{"type": "System.Double", "data": "1.5"}]}}]}`` (or ``POST /<name>`` with the same body) answers
  ``{"values": [{"ParamName", "InnerTree": {"{0}": [{"type", "data"}]}}], "warnings": [...]}``; geometry
  items carry rhino3dm's ``Encode()`` JSON, lines ``{"From": {X, Y, Z}, "To": {X, Y, Z}}``;
* a user error (bad value, failing node, unknown component) is HTTP 500 with ``{"values": [],
  "errors": [message]}`` (ghhops-server's convention), no stack trace; the server keeps serving.

Solves run through the engine with the disk cache (a repeated solve is a cache hit), one at a time,
with the run's progress on stderr.
"""
from __future__ import annotations

import json
import math
import sys
import threading
import time
import traceback
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from .errors import InternalNodeError, UserError, ValidationErrors

__all__ = ["GraphComponent", "HopsApp", "encode_outputs", "make_server", "serve"]

#: the polyline input of a served graph that has a BoundaryInput node
BOUNDARY_INPUT = "boundary"


def _log(msg: str) -> None:
    print(f"[serve] {msg}", file=sys.stderr, flush=True)


def _error_text(e: UserError) -> str:
    if isinstance(e, ValidationErrors):
        return "\n".join(str(x) for x in e.errors)
    return str(e)


class _Encoded:
    """Output items already in Hops' ``{"type", "data"}`` form."""

    def __init__(self, items: list):
        self.items = items


class _Line:
    """A line as Hops serializes ``Rhino.Geometry.Line``: ``{"From": {X, Y, Z}, "To": {X, Y, Z}}``."""

    def __init__(self, a, b):
        self.a, self.b = [float(x) for x in a], [float(x) for x in b]

    def encode(self) -> dict:
        return {"From": dict(zip("XYZ", self.a)), "To": dict(zip("XYZ", self.b))}


def _decode_item(item: dict, kind: str):
    """One data-tree item ``{"type", "data"}`` as a Python value of ``kind`` (number, integer, boolean,
    text, curve). Raises ValueError with a readable message."""
    data = item.get("data")
    if kind == "curve":
        import rhino3dm

        obj = json.loads(data) if isinstance(data, str) else data
        geom = rhino3dm.CommonObject.Decode(obj)
        if geom is None:
            raise ValueError(f"cannot decode a curve from an item of type {item.get('type')!r}")
        return geom
    if isinstance(data, str):
        try:
            value = json.loads(data)
        except ValueError:
            value = data
    else:
        value = data
    if kind == "text":
        return value if isinstance(value, str) else (data if isinstance(data, str) else json.dumps(value))
    if kind == "boolean":
        if isinstance(value, str) and value.lower() in ("true", "false"):
            return value.lower() == "true"
        if isinstance(value, bool):
            return value
        raise ValueError(f"expected true or false, got {data!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"expected a number, got {data!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"expected a finite number, got {data!r}")
    if kind == "integer":
        if x != round(x):
            raise ValueError(f"expected an integer, got {data!r}")
        return int(round(x))
    return x


def _tree_items(entry: dict) -> list:
    """The items of a data tree, branches in path order (Hops sends ``{"{0}": [...]}`` for item access)."""
    tree = entry.get("InnerTree") or {}
    if not isinstance(tree, dict):
        raise ValueError("InnerTree must be an object of branches")
    def path(key: str):  # "{0;2}" -> (0, 2): numeric order of Grasshopper paths
        try:
            return tuple(int(x) for x in str(key).strip("{}").split(";") if x != "")
        except ValueError:
            return (float("inf"), str(key))

    out = []
    for key in sorted(tree, key=path):
        out.extend(tree[key] or [])
    return out


class GraphComponent:
    """One served graph: its Hops description and its solve."""

    def __init__(self, path: str | Path, cache_dir=None, use_cache: bool = True):
        from .api import graph_slug, load_graph, prepare

        self.path = str(path)
        self.graph = load_graph(self.path)
        res = prepare(self.graph)  # fail at start for a graph that does not validate
        self.name = graph_slug(self.graph.name)
        self.uri = f"/{self.name}"
        self.cache_dir, self.use_cache = cache_dir, use_cache
        self.boundary_node = next((n for n in res.order if res.classes[n].type_id == "BoundaryInput"), None)
        self.structure_ref = self._find_structure(res)
        if self.structure_ref is None:
            raise UserError(f"{self.path}: the graph has no Structure output to serve (members and panels)")
        self.summary = dict(self.graph.doc.get("summary") or {})
        #: name of the polyline input (``boundary``, or ``boundary_curve`` if a graph parameter is so named)
        self.curve_input = BOUNDARY_INPUT if BOUNDARY_INPUT not in self.graph.params else f"{BOUNDARY_INPUT}_curve"
        taken = {"members", "panels", "axial_force_kN", self.curve_input, *self.graph.params}
        #: output name per summary label (a label that collides with another name gets " (summary)")
        self.summary_names = {k: (f"{k} (summary)" if k in taken else k) for k in self.summary}
        self.params = dict(self.graph.params)
        self._geometry: dict = {}  # structure digest -> encoded members, panels, forces (insertion ordered)

    @staticmethod
    def _find_structure(res) -> str | None:
        for ref in res.graph.outputs.values():
            if res.classes[ref.node].outputs[ref.port].type == "Structure":
                return str(ref)
        for nid in reversed(res.order):
            for port, spec in res.classes[nid].outputs.items():
                if spec.type == "Structure":
                    return f"{nid}.{port}"
        return None

    # -- description --------------------------------------------------------------------------
    def input_kinds(self) -> list[tuple[str, str]]:
        kinds = {"float": "number", "int": "integer", "bool": "boolean"}
        out = [(name, kinds.get(spec.get("type"), "text")) for name, spec in self.params.items()]
        if self.boundary_node is not None:
            out.append((self.curve_input, "curve"))
        return out

    def output_names(self) -> list[str]:
        return ["members", "panels", "axial_force_kN"] + [self.summary_names[k] for k in self.summary]

    def describe(self) -> dict:
        """The component's Hops description."""
        params = []
        for name, kind in self.input_kinds():
            if kind == "curve":
                desc = (f"optional closed polyline (m): replaces the polygon (x, y) and heights (z) of node "
                        f"{self.boundary_node!r}; the edge supports stay the graph's")
                params.append(_param(name, kind, desc))
                continue
            spec = self.params[name]
            bits = [spec.get("doc", "")]
            if spec.get("unit"):
                bits.append(f"unit {spec['unit']}")
            if spec.get("min") is not None or spec.get("max") is not None:
                bits.append(f"range [{spec.get('min', '-inf')}, {spec.get('max', 'inf')}]")
            if spec.get("choices") is not None:
                bits.append(f"one of {spec['choices']}")
            if kind == "text" and spec.get("type") in ("array", "json"):
                bits.append("JSON text")
            bits.append(f"default {json.dumps(spec.get('default'))}")
            default = spec.get("default")
            if kind == "text" and not isinstance(default, str) and default is not None:
                default = json.dumps(default)
            params.append(_param(name, kind, "; ".join(x for x in bits if x), default=default))
        outputs = [_param("members", "line", "the structure's members as lines (m)", many=True),
                   _param("panels", "mesh", "one planar mesh per panel (m)", many=True),
                   _param("axial_force_kN", "number", "axial force per member (kN, tension positive), in the order "
                          "of members", many=True)]
        outputs += [_param(self.summary_names[label], "number", f"summary: {ref} (NaN if the node did not report it)")
                    for label, ref in self.summary.items()]
        return {"Uri": self.uri, "Name": self.name, "Nickname": self.name,
                "Description": (self.graph.doc.get("doc") or self.graph.name)[:2000],
                "Category": "nodegraph", "Subcategory": "graphs", "Inputs": params, "Outputs": outputs}

    # -- solve --------------------------------------------------------------------------------
    def parse_inputs(self, payload: dict) -> dict:
        """Graph overrides from a Hops solve request; absent inputs and empty trees keep the graph's value."""
        given = {}
        for entry in payload.get("values") or []:
            if isinstance(entry, dict) and "ParamName" in entry:
                given[entry["ParamName"]] = entry
        kinds = dict(self.input_kinds())
        unknown = sorted(set(given) - set(kinds))
        if unknown:
            raise UserError(f"unknown input {unknown[0]!r} for component {self.name!r}",
                            hint=f"inputs: {', '.join(kinds)}")
        overrides: dict[str, Any] = {}
        for name, kind in kinds.items():
            if name not in given:
                continue
            try:
                items = _tree_items(given[name])
                if not items:
                    continue
                values = [_decode_item(it, kind) for it in items]
            except (ValueError, KeyError, TypeError) as e:
                raise UserError(f"input {name!r}: {e}") from None
            if kind == "curve":
                overrides.update(self._boundary_overrides(values))
                continue
            spec = self.params[name]
            if spec.get("type") in ("array", "json"):
                try:
                    value = json.loads(values[0]) if len(values) == 1 else values
                except ValueError:
                    raise UserError(f"input {name!r}: expected JSON text, got {values[0]!r}") from None
            else:
                if len(values) != 1:
                    raise UserError(f"input {name!r} takes one value, got {len(values)}")
                value = values[0]
            overrides[name] = value
        return overrides

    def _boundary_overrides(self, curves: list) -> dict:
        from nodes.rhino_io import curve_points

        if len(curves) != 1:
            raise UserError(f"input {self.curve_input!r} takes one closed polyline, got {len(curves)} curves")
        pts = curve_points(curves[0])
        if pts is None:
            raise UserError(f"input {self.curve_input!r} must be a polyline (a curve of straight segments)")
        if len(pts) < 4 or not all(abs(a - b) <= 1e-9 * max(1.0, abs(a)) for a, b in zip(pts[0], pts[-1])):
            raise UserError(f"input {self.curve_input!r} must be a closed polyline with at least 3 vertices")
        P = pts[:-1]
        b = self.boundary_node
        return {f"{b}.polygon": P[:, :2].tolist(), f"{b}.z": P[:, 2].tolist(), f"{b}.source": None}

    def targets(self) -> list[str]:
        t = [self.structure_ref]
        for ref in self.summary.values():
            node = ref.split(".", 1)[0]
            if node in self.graph.nodes and not any(x.split(".")[0] == node for x in t):
                t.append(node)
        return t

    def solve(self, overrides: dict, events=None) -> tuple[list, dict]:
        """Run the graph with ``overrides``; returns (output values in :meth:`output_names` order, report)."""
        import numpy as np

        from .api import run

        result = run(self.path, overrides=overrides, targets=self.targets(), out_dir=None, cache_dir=self.cache_dir,
                     use_cache=self.use_cache, events=events)
        node, port = self.structure_ref.split(".", 1)
        digest = result.report["nodes"][node]["outputs"][port]
        geometry = self._geometry.get(digest)
        if geometry is None:  # encoded once per structure (content digest): a cached solve reuses it
            s = result.node_outputs[node][port]
            V = np.asarray(s["V"], float)
            E = np.asarray(s["edges"], np.int64)
            lines = [_Line(V[i], V[j]) for i, j in E]
            axial = (np.asarray(s.get("axial_force", np.zeros(len(E))), float) / 1e3).tolist()
            geometry = [_Encoded([_encode_item(x, "line") for x in lines]),
                        _Encoded([_encode_item(x, "mesh") for x in self.panel_meshes(s)]),
                        _Encoded([_encode_item(x, "number") for x in axial])]
            self._geometry[digest] = geometry
            while len(self._geometry) > 8:
                self._geometry.pop(next(iter(self._geometry)))
        summary = result.report.get("summary") or {}
        nums = [float(summary[k]) if isinstance(summary.get(k), (int, float)) else float("nan") for k in self.summary]
        return geometry + nums, result.report

    @staticmethod
    def panel_meshes(structure: dict) -> list:
        import numpy as np

        from nodes.rhino_io import panel_faces, rhino_mesh

        V = np.asarray(structure["V"], float)
        fv = np.asarray(structure.get("face_vertices", np.zeros(0, np.int64)), np.int64)
        fo = np.asarray(structure.get("face_offsets", np.zeros(1, np.int64)), np.int64)
        out = []
        for f in range(len(fo) - 1):
            ids = fv[fo[f]:fo[f + 1]]
            out.append(rhino_mesh(V[ids], panel_faces(len(ids))))
        return out


#: Hops parameter and result types per kind
_KINDS = {"number": ("Number", "System.Double"), "integer": ("Integer", "System.Int32"),
          "boolean": ("Boolean", "System.Boolean"), "text": ("Text", "System.String"),
          "curve": ("Curve", "Rhino.Geometry.Curve"), "line": ("Line", "Rhino.Geometry.Line"),
          "mesh": ("Mesh", "Rhino.Geometry.Mesh")}


def _param(name: str, kind: str, desc: str, *, many: bool = False, default=None) -> dict:
    ptype, rtype = _KINDS[kind]
    d = {"Name": name, "Nickname": name, "Description": desc, "ParamType": ptype, "ResultType": rtype,
         "AtLeast": 1, "AtMost": 2147483647 if many else 1}
    if default is not None:
        d["Default"] = default
    return d


def _encode_item(value, kind: str) -> dict:
    rtype = _KINDS[kind][1]
    if kind == "line":
        data = json.dumps(value.encode())
    elif kind == "mesh":
        data = json.dumps(value.Encode())
    else:
        data = json.dumps(value)
    return {"type": rtype, "data": data}


def encode_outputs(description: dict, values: list) -> list:
    """The solve answer's ``values``: one data tree (branch ``{0}``) per output."""
    kinds = {v[0]: k for k, v in _KINDS.items()}
    out = []
    for spec, value in zip(description["Outputs"], values):
        kind = kinds[spec["ParamType"]]
        if isinstance(value, _Encoded):
            encoded = value.items
        else:
            encoded = [_encode_item(v, kind) for v in (value if isinstance(value, list) else [value])]
        out.append({"ParamName": spec["Name"], "InnerTree": {"{0}": encoded}})
    return out


class HopsApp:
    """The served components: descriptions and solves (HTTP-free, so that tests can call it directly)."""

    def __init__(self, graphs: list, cache_dir=None, use_cache: bool = True):
        try:
            import rhino3dm  # noqa: F401  (curves in, meshes out)
        except ImportError:
            raise UserError("nodegraph serve needs the rhino3dm package", hint="pip install rhino3dm") from None
        self.components: dict[str, GraphComponent] = {}
        self.lock = threading.Lock()  # one solve at a time: the cores and the cache are shared
        for g in graphs:
            c = GraphComponent(g, cache_dir, use_cache)
            if c.uri in self.components:
                raise UserError(f"two served graphs have the name {c.name!r}: {self.components[c.uri].path} and {g}")
            self.components[c.uri] = c

    def query(self, uri: str) -> tuple[int, dict | list]:
        if uri in ("", "/"):
            return 200, [c.describe() for c in self.components.values()]
        c = self.components.get(uri.rstrip("/"))
        if c is None:
            return 404, {"values": [], "errors": [f"no component {uri!r}; components: "
                                                  f"{', '.join(self.components) or '(none)'}"]}
        return 200, c.describe()

    def solve(self, uri: str, payload: bytes) -> tuple[int, dict]:
        """Answer a solve request (``/solve`` with a ``pointer``, or ``/<name>``): (HTTP status, body)."""
        t0 = time.perf_counter()
        name = uri
        try:
            try:
                data = json.loads(payload or b"null")
            except ValueError as e:
                raise UserError(f"the request body is not JSON: {e}") from None
            if not isinstance(data, dict):
                raise UserError("the request body must be a JSON object with \"values\"")
            if uri.rstrip("/") == "/solve":
                pointer = str(data.get("pointer") or "")
                name = pointer if pointer.startswith("/") else "/" + pointer
            c = self.components.get(name.rstrip("/"))
            if c is None:
                raise UserError(f"no component {name!r}; components: {', '.join(self.components) or '(none)'}")
            overrides = c.parse_inputs(data)
            shown = {k: v for k, v in overrides.items() if not k.endswith((".polygon", ".z"))}
            _log(f"solve {c.name} {json.dumps(shown)[:300]}")
            from .events import Events, TerminalPrinter

            with self.lock:
                values, report = c.solve(overrides, Events(TerminalPrinter(stream=sys.stderr)))
            desc = c.describe()
            body = {"values": encode_outputs(desc, values)}
            if report.get("warnings"):
                body["warnings"] = list(report["warnings"])
            hits = sum(n.get("cache") == "hit" for n in report["nodes"].values())
            _log(f"solved {c.name} in {time.perf_counter() - t0:.2f} s ({hits} of {len(report['nodes'])} nodes "
                 "from the cache)")
            return 200, body
        except UserError as e:
            _log(f"error {name}: {_error_text(e)}")
            return 500, {"values": [], "errors": [_error_text(e)]}
        except InternalNodeError as e:
            _log(f"internal error {name}: {e}; traceback in {e.traceback_path}")
            return 500, {"values": [], "errors": [f"internal error in node {e.node!r}: {e} (see the server log)"]}
        except Exception as e:  # a bug: the trace goes to the server log, not to Grasshopper
            _log(f"internal error {name}: {type(e).__name__}: {e}\n{traceback.format_exc()}")
            return 500, {"values": [], "errors": [f"internal error: {type(e).__name__}: {e} (see the server log)"]}


def make_server(app: HopsApp, host: str = "127.0.0.1", port: int = 5000) -> ThreadingHTTPServer:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, fmt, *args):
            _log(f"{self.address_string()} {fmt % args}")

        def _send(self, status: int, body: str) -> None:
            data = body.encode("utf-8")
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def do_HEAD(self):
            self.send_response(200)
            self.end_headers()

        def do_GET(self):
            uri = self.path.split("?")[0]
            if uri == "/solve":
                return self._send(405, json.dumps({"errors": ["use POST /solve"]}))
            status, body = app.query(uri)
            self._send(status, json.dumps(body))

        def do_POST(self):
            uri = self.path.split("?")[0]
            try:
                length = int(self.headers.get("Content-Length") or 0)
            except ValueError:
                length = 0
            payload = self.rfile.read(length) if length > 0 else b""
            status, body = app.solve(uri, payload)
            self._send(status, json.dumps(body))

    httpd = ThreadingHTTPServer((host, port), Handler)
    httpd.daemon_threads = True
    return httpd


def serve(graphs: list, host: str = "127.0.0.1", port: int = 5000, cache_dir=None, use_cache: bool = True) -> int:
    app = HopsApp(graphs, cache_dir, use_cache)
    try:
        httpd = make_server(app, host, port)
    except OSError as e:
        raise UserError(f"cannot listen on {host}:{port}: {e.strerror or e}",
                        hint="is another server on that port? choose one with --port") from None
    h, p = httpd.server_address[:2]
    where = "localhost only" if h in ("127.0.0.1", "::1", "localhost") else "ALL interfaces the address reaches"
    _log(f"serving {len(app.components)} graph(s) as Hops components on http://{h}:{p}/ ({where})")
    for c in app.components.values():
        _log(f"  http://{h}:{p}{c.uri}  <- {c.path}  inputs: {', '.join(n for n, _ in c.input_kinds()) or '(none)'}")
    _log("in Grasshopper: a Hops component with Path = the URL above; Ctrl-C stops the server")
    try:
        httpd.serve_forever()
    except KeyboardInterrupt:
        _log("stopped")
    finally:
        httpd.server_close()
    return 0
