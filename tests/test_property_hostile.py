"""Property: a mutated example graph (types, values, structure, encodings) is either valid or refused with
exit 2 (3 for a node's own failure at run time), every error naming a node, a JSON pointer or the parse
position; never a traceback, an internal error or a signal. Bounded so that CI can afford it."""
import contextlib
import io
import json
import re
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st

from nodegraph.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GRAPHS = sorted((ROOT / "graphs").glob("*.json"))
DOCS = {p.name: json.loads(p.read_text()) for p in GRAPHS}
SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def _paths(doc):
    out, stack = [], [((), doc)]
    while stack:
        p, v = stack.pop()
        out.append(p)
        if isinstance(v, dict):
            stack.extend((p + (k,), x) for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((p + (i,), x) for i, x in enumerate(v[:6]))
    return sorted(out, key=lambda p: [str(x) for x in p])


def _get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


LEAVES = (st.none() | st.booleans() | st.integers(-10**30, 10**30) | st.sampled_from([0, -1, 10**400, 2**63])
          | st.floats(allow_nan=False, allow_infinity=False) | st.sampled_from([1e308, -1e308, 1e-300, 0.0])
          | st.text(max_size=12) | st.sampled_from(["x" * 5000, "a.b", "{", "\ud800", "corner_diagonals"]))
VALUES = st.recursive(LEAVES, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=3),
                      max_leaves=8)
NUMBER = re.compile(r"(?<![\w.\"])-?\d+(\.\d+)?([eE][-+]?\d+)?")


@st.composite
def mutated(draw):
    """(bytes of a graph file, description)."""
    name = draw(st.sampled_from(sorted(DOCS)))
    doc = json.loads(json.dumps(DOCS[name]))
    kind = draw(st.sampled_from(["replace", "replace", "scale", "delete", "add", "relink", "rename", "encoding"]))
    paths = [p for p in _paths(doc) if p]
    path = draw(st.sampled_from(paths))
    parent, key = _get(doc, path[:-1]), path[-1]
    desc = f"{name}: {kind} at /{'/'.join(map(str, path))}"
    if kind == "replace":
        parent[key] = draw(VALUES)
    elif kind == "scale":
        nums = [p for p in paths if isinstance(_get(doc, p), (int, float)) and not isinstance(_get(doc, p), bool)]
        if nums:
            p = draw(st.sampled_from(nums))
            v = _get(doc, p)
            _get(doc, p[:-1])[p[-1]] = v * draw(st.sampled_from([0, -1, 1e300, 1e-300, 1.5, 10**6]))
            desc = f"{name}: scale /{'/'.join(map(str, p))}"
    elif kind == "delete":
        if isinstance(parent, dict):
            del parent[key]
        else:
            parent.pop(key)
    elif kind == "add":
        if isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(VALUES)
        else:
            parent.append(draw(VALUES))
    elif kind == "relink":
        links = [p for p in paths if p[-1] == "from"]
        if links:
            p = draw(st.sampled_from(links))
            nodes = sorted(doc["nodes"])
            target = draw(st.sampled_from(nodes + ["nowhere"]))
            port = draw(st.sampled_from(["mesh", "boundary", "field", "structure", "x", ""]))
            _get(doc, p[:-1])["from"] = f"{target}.{port}"
    elif kind == "rename":
        nodes = sorted(doc["nodes"])
        old = draw(st.sampled_from(nodes))
        doc["nodes"][draw(st.sampled_from(["renamed", "bad id!", "", nodes[0]]))] = doc["nodes"].pop(old)
    text = json.dumps(doc, ensure_ascii=draw(st.booleans()))
    if kind == "encoding":
        enc = draw(st.sampled_from(["dupkey", "nan", "truncate", "bom", "latin1", "surrogate", "deep", "bigint",
                                    "nul"]))
        desc = f"{name}: encoding {enc}"
        if enc == "dupkey":
            text = '{"format": "evil", ' + text[1:]
        elif enc == "nan":
            m = list(NUMBER.finditer(text))
            if m:
                i = draw(st.integers(0, len(m) - 1))
                text = text[:m[i].start()] + draw(st.sampled_from(["NaN", "Infinity", "-Infinity"])) + text[m[i].end():]
        elif enc == "truncate":
            text = text[:draw(st.integers(0, max(0, len(text) - 1)))]
        elif enc == "bom":
            text = "\ufeff" + text
        elif enc == "latin1":
            return text.replace('"name": "', '"name": "\u00e9', 1).encode("latin-1", "replace"), desc
        elif enc == "surrogate":
            text = text.replace('"name": "', '"name": "\\udc80', 1)
        elif enc == "deep":
            text = text.replace('"nodes": {', '"ui": {"x": ' + "[" * 3000 + "]" * 3000 + '}, "nodes": {', 1)
        elif enc == "bigint":
            m = list(NUMBER.finditer(text))
            if m:
                i = draw(st.integers(0, len(m) - 1))
                text = text[:m[i].start()] + "7" * draw(st.sampled_from([400, 4000, 5000])) + text[m[i].end():]
        elif enc == "nul":
            text = text.replace('"name": "', '"name": "\\u0000', 1)
    return text.encode("utf-8", "surrogatepass"), desc


def cli(*argv) -> tuple[int, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main([str(a) for a in argv])
    return rc, err.getvalue()


def check_messages(rc: int, err: str, desc: str) -> None:
    assert "Traceback" not in err and "internal error" not in err, (desc, err[:2000])
    if rc != 0:
        lines = [ln for ln in err.splitlines() if ln.startswith("error:")]
        assert lines, (desc, err[:2000])
        for ln in lines:
            assert (" at /" in ln or "node '" in ln or "line " in ln or "(at " in ln or "at ''" in ln
                    or ln.endswith(" at )")), (desc, ln[:500])
        assert len(err) < 20000, (desc, len(err))


@settings(max_examples=100, **SETTINGS)
@given(case=mutated())
def test_mutated_example_graphs_validate_cleanly(tmp_path, case):
    data, desc = case
    p = tmp_path / "g.json"
    p.write_bytes(data)
    rc, err = cli("validate", p)
    assert rc in (0, 2), (desc, rc, err[:2000])
    check_messages(rc, err, desc)


BOUNDARY = {name: nid for name, doc in DOCS.items() for nid, n in doc["nodes"].items() if n["type"] == "BoundaryInput"}


@st.composite
def boundary_case(draw):
    name = draw(st.sampled_from(sorted(BOUNDARY)))
    doc = json.loads(json.dumps(DOCS[name]))
    nid = BOUNDARY[name]
    params = doc["nodes"][nid].setdefault("params", {})
    key = draw(st.sampled_from(["polygon", "z", "support", "forces", "edge_length", "target_vertices", "creases",
                                "min_angle_deg"]))
    poly = params.get("polygon")
    value = draw(st.one_of(
        VALUES,
        st.lists(st.lists(st.floats(-1e12, 1e12), min_size=2, max_size=2), min_size=0, max_size=7),
        st.sampled_from([[[0, 0], [1, 0], [2, 0]], [[0, 0], [1e3, 0], [1e3, 1e-9], [0, 1e-9]],
                         [[0, 0], [1, 1], [1, 0], [0, 1]], [[1e9, 1e9], [1e9 + 1, 1e9], [1e9, 1e9 + 1]],
                         [[0.5, 2.7]], [[0, 2]], 1e-300, 1e308, 0.0, 10, 1_000_000]),
    ))
    if isinstance(params.get(key), dict):  # a graph parameter reference: set the graph parameter instead
        doc["params"][params[key]["param"]]["default"] = value
    else:
        params[key] = value
    return doc, nid, f"{name}: {nid}.{key} = {str(value)[:80]} (polygon {str(poly)[:40]})"


@settings(max_examples=40, **SETTINGS)
@given(case=boundary_case())
def test_mutated_boundary_runs_cleanly(tmp_path, case):
    """The first node of each example graph, run for real (no cache) when its parameters validate and
    its mesh is small: exit 0, 2 or 3, never a crash."""
    from nodes.boundary import estimate_mesh_size

    doc, nid, desc = case
    p = tmp_path / "g.json"
    p.write_text(json.dumps(doc))
    rc, err = cli("validate", p)
    assert rc in (0, 2), (desc, err[:2000])
    check_messages(rc, err, desc)
    if rc != 0:
        return
    params = doc["nodes"][nid]["params"]
    vals = {k: (doc["params"][v["param"]]["default"] if isinstance(v, dict) and "param" in v else v)
            for k, v in params.items()}
    try:
        est = estimate_mesh_size(vals["polygon"], vals.get("edge_length"), vals.get("target_vertices", 1000))
    except Exception:
        est = {"triangles": 0}
    if est["triangles"] > 30_000:
        return  # valid and big: not what this bounded test pays for
    rc, err = cli("run", p, "--target", f"{nid}.", "--no-cache", "--out", tmp_path / "out", "--quiet", "--force")
    assert rc in (0, 2, 3), (desc, rc, err[:2000])
    check_messages(rc, err, desc)
