"""Hostile but fair graph files and parameters: exit 2 with a message naming the place, never a crash."""
import json
import subprocess
import tracemalloc

import numpy as np
import pytest
from conftest import NODEGRAPH_EXE

import nodegraph
from nodegraph.errors import NodeError, UserError
from nodegraph.testing import run_node

SQUARE = [[0, 0], [1, 0], [1, 1], [0, 1]]


def bgraph(**params):
    return {"format": "nodegraph", "format_version": 1, "name": "b",
            "nodes": {"b": {"type": "BoundaryInput", "params": {"polygon": SQUARE, **params}}},
            "outputs": {"mesh": "b.mesh"}}


def errors_of(doc_or_path, **kw):
    return nodegraph.validate_graph(doc_or_path, **kw)


def pointers(errs):
    return [e.pointer for e in errs]


def write(tmp_path, text):
    p = tmp_path / "g.json"
    p.write_text(text, encoding="utf-8")
    return p


TOY = '{"format": "nodegraph", "format_version": 1, "name": "t", "nodes": {"s": {"type": "toy.Source"}}}'


def test_duplicate_keys_rejected_with_pointer(tmp_path, toy_registry):
    p = write(tmp_path, '{"format": "evil", "format": "nodegraph", "format_version": 1, "name": "t", '
                        '"nodes": {"s": {"type": "toy.Source", "params": {"n": 1, "n": 2}}}}')
    errs = errors_of(p, registry=toy_registry)
    assert pointers(errs) == ["/format", "/nodes/s/params/n"]
    assert all("duplicate key" in e.message for e in errs) and errs[1].node == "s"


def test_deep_nesting_and_huge_integers_are_user_errors(tmp_path, toy_registry):
    for text in ("[" * 100000 + "]" * 100000,
                 TOY[:-1] + ', "doc": "x", "ui": {"a": ' + "[" * 50 + "]" * 50 + "}}",
                 TOY.replace('"toy.Source"}', '"toy.Source", "params": {"n": ' + "9" * 5000 + "}}")):
        errs = errors_of(write(tmp_path, text), registry=toy_registry)
        assert errs and all(len(str(e)) < 400 for e in errs), errs
    errs = errors_of(write(tmp_path, TOY[:-1] + ', "ui": {"a": ' + "[" * 50 + "]" * 50 + "}}"), registry=toy_registry)
    assert "nested more than" in errs[0].message and errs[0].pointer.startswith("/ui/a/0/0")
    # a 4000-digit integer for an int parameter: a message, no OverflowError
    g = json.loads(TOY)
    g["nodes"]["s"]["params"] = {"n": int("9" * 4000)}
    errs = errors_of(g, registry=toy_registry)
    assert pointers(errs) == ["/nodes/s/params/n"] and "digits" in errs[0].message and len(errs[0].message) < 200


def test_nan_and_lone_surrogates_rejected(tmp_path, toy_registry):
    doc = TOY[:-1] + ', "params": {"k": {"type": "float", "default": NaN}, "m": {"type": "float", "default": 1, ' \
                     '"min": NaN}}}'
    errs = errors_of(write(tmp_path, doc), registry=toy_registry)
    assert pointers(errs) == ["/params/k/default", "/params/m/min"] and "not a JSON number" in errs[0].message
    g = json.loads(TOY)
    g["params"] = {"m": {"type": "float", "default": 1.0, "min": float("nan")}}
    assert pointers(errors_of(g, registry=toy_registry)) == ["/params/m/min"]
    errs = errors_of(write(tmp_path, TOY.replace('"name": "t"', '"name": "a\\ud800b"')), registry=toy_registry)
    assert pointers(errs) == ["/name"] and "Unicode" in errs[0].message
    with pytest.raises(UserError, match="not a JSON number"):
        from nodegraph.cli import parse_value

        parse_value("NaN")


def test_cli_hostile_files_exit_2_without_traceback(tmp_path, cli_env):
    cases = {"dup": '{"format": "evil", "format": "nodegraph", "format_version": 1, "name": "t", "nodes": {}}',
             "deep": "[" * 5000 + "]" * 5000,
             "bigint": TOY.replace('"toy.Source"}', '"toy.Source", "params": {"n": ' + "9" * 5000 + "}}"),
             "surrogate": TOY.replace('"name": "t"', '"name": "\\udcff"'),
             "huge": TOY.replace('"toy.Source"}', '"toy.Source", "params": {"n": "' + "x" * 10_000_000 + '"}}')}
    for name, text in cases.items():
        p = tmp_path / f"{name}.json"
        p.write_text(text)
        r = subprocess.run(NODEGRAPH_EXE + ["run", str(p), "--out", str(tmp_path / "o"), "-q"], env=cli_env,
                           capture_output=True, text=True)
        assert r.returncode == 2, (name, r.stderr[:500])
        assert "Traceback" not in r.stderr and "internal error" not in r.stderr and len(r.stderr) < 3000, name
        assert "/" in r.stderr or "JSON" in r.stderr, name  # a JSON pointer or the parse position


def test_node_param_checks_run_at_validation_time():
    cases = {
        "polygon": dict(polygon=[[0, 0, 0], [1, 0, 0], [0, 1, 0]]),
        "support": dict(support=["fixed", "none"]),
        "support ": dict(support={}),
        "z": dict(z=[0.0, 1.0, 2.0]),
        "forces": dict(forces=[[1, 0]]),
        "edge_length": dict(edge_length=0.0),
        "creases": dict(creases=[[0.5, 2.7]]),
    }
    for field, params in cases.items():
        errs = errors_of(bgraph(**params))
        assert pointers(errs) == [f"/nodes/b/params/{field.strip()}"], (field, errs)
    errs = errors_of(bgraph(creases=[[0, 7]]))
    assert pointers(errs) == ["/nodes/b/params/creases"] and "0..3" in errs[0].message
    errs = errors_of(bgraph(polygon=[[0, 0], [1, 0], [1, 0], [0, 1]]))
    assert pointers(errs) == ["/nodes/b/params/polygon"] and "coincide" in errs[0].message
    errs = errors_of(bgraph(polygon=[[0, 0], [1, 1], [2, 2]]))
    assert pointers(errs) == ["/nodes/b/params/polygon"] and "collinear" in errs[0].message


def test_creases_are_never_truncated():
    with pytest.raises(NodeError, match="not an integer") as e:
        run_node(nodegraph.registry.default_registry().get("BoundaryInput"),
                 params=dict(polygon=SQUARE, creases=[[0.5, 2.7]]))
    assert e.value.param == "creases"


def test_long_values_are_cut_in_messages():
    errs = errors_of(bgraph(polygon="x" * 10_000_000))
    assert errs and all(len(str(e)) < 500 for e in errs)
    errs = errors_of(bgraph(support=["fixed"] * 4 + ["y" * 1_000_000]))
    assert errs and all(len(str(e)) < 500 for e in errs)


def B(**params):
    return run_node(nodegraph.registry.default_registry().get("BoundaryInput"), params=params)


@pytest.mark.parametrize("h", [1e-300, 1e-30, 1e-5])
def test_tiny_edge_length_refused_with_numbers(h):
    B(polygon=SQUARE, target_vertices=10)  # imports done before memory is traced
    tracemalloc.start()
    with pytest.raises(NodeError, match="triangles") as e:
        B(polygon=SQUARE, edge_length=h)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert e.value.param == "edge_length" and "limit is 2,200,000" in str(e.value)
    assert peak < 5e6  # refused before allocating anything (not by a MemoryError)
    assert pointers(errors_of(bgraph(edge_length=h))) == ["/nodes/b/params/edge_length"]


def test_huge_edge_length_meshes_like_the_span():
    big, _ = B(polygon=SQUARE, edge_length=1e308)  # used to crash Triangle (segmentation fault)
    span, _ = B(polygon=SQUARE, edge_length=float(np.sqrt(2.0)))
    assert np.array_equal(big["mesh"]["F"], span["mesh"]["F"]) and np.array_equal(big["mesh"]["V"], span["mesh"]["V"])
    assert big["mesh"]["edge_length"] == 1e308


@pytest.mark.parametrize("L,w", [(1000.0, 1e-8), (1.0, 1e-10)])
def test_slivers_refused_before_allocating(L, w):
    poly = [[0, 0], [L, 0], [L, w], [0, w]]
    assert errors_of(bgraph()) == []  # the catalogue is loaded before memory is traced
    tracemalloc.start()
    errs = errors_of(bgraph(polygon=poly))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20e6  # used to allocate 2.4-3.1 GB before a MemoryError / std::bad_alloc
    assert pointers(errs) == ["/nodes/b/params/target_vertices"] and "wide" in errs[0].message
    with pytest.raises(NodeError, match="triangles") as e:
        B(polygon=poly)
    assert e.value.param == "target_vertices"  # the parameter that set the edge length, not edge_length


def _brute_self_intersection(P):
    """The O(n^2) reference: all pairs of non-adjacent edges."""
    from nodes import boundary

    n = len(P)
    old = boundary._edge_pairs_near
    try:
        def all_pairs(P, pad):
            i, j = np.triu_indices(n, k=2)
            keep = ~((i == 0) & (j == n - 1))
            return i[keep], j[keep]
        boundary._edge_pairs_near = all_pairs
        return boundary._self_intersection(P)
    finally:
        boundary._edge_pairs_near = old


def test_self_intersection_check_scales_and_agrees_with_all_pairs():
    from nodes.boundary import _self_intersection, make_boundary

    rng = np.random.default_rng(3)
    for _ in range(40):
        P = rng.random((int(rng.integers(4, 12)), 2)).round(1)  # rounded: touching and collinear cases too
        assert _self_intersection(P) == _brute_self_intersection(P)
    t = np.linspace(0, 2 * np.pi, 10_000, endpoint=False)
    circle = np.c_[np.cos(t), np.sin(t)]
    assert _self_intersection(circle) is None
    b = make_boundary(circle)  # used to need ~ n^2 memory (MemoryError at 10,000 vertices)
    assert b["polygon"].shape == (10_000, 2)
    bad = circle.copy()
    bad[5000] = [2.0, 0.0]
    hit = _self_intersection(bad)
    assert hit is not None and (4999 in hit or 5000 in hit)  # an edge to the moved vertex crosses the circle


def test_huge_polygon_refused_at_once():
    from nodes.boundary import BoundaryError, make_boundary

    t = np.linspace(0, 2 * np.pi, 2_300_000, endpoint=False)
    P = np.c_[np.cos(t), np.sin(t)]
    tracemalloc.start()
    with pytest.raises(BoundaryError, match="2,200,000"):
        make_boundary(P)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 1e6  # refused before any O(n) array is made (the input alone is 37 MB)


def test_target_vertices_at_its_declared_maximum_is_accepted():
    cls = nodegraph.registry.default_registry().get("BoundaryInput")
    assert cls.params["target_vertices"].max == 1_000_000
    assert errors_of(bgraph(target_vertices=1_000_000)) == []
    assert pointers(errors_of(bgraph(target_vertices=1_000_001))) == ["/nodes/b/params/target_vertices"]


def test_far_away_and_degenerate_polygons():
    out, m = B(polygon=(np.array(SQUARE) + 1e9).tolist(), target_vertices=50)
    assert m["area_m2"] == pytest.approx(1.0, rel=1e-9)
    with pytest.raises(NodeError, match="collinear") as e:
        B(polygon=[[0, 0], [1, 0], [2, 0]])
    assert e.value.param == "polygon"


def test_quad_edge_length_refused_with_numbers():
    from nodes.quad.node import MAX_QUADS, quad_count_error

    msg = quad_count_error([[0, 0], [10, 0], [10, 10], [0, 10]], 0.01)
    assert msg and "1e+06 quads" in msg and f"{MAX_QUADS:,}" in msg
    assert quad_count_error([[0, 0], [10, 0], [10, 10], [0, 10]], 1.0) is None


@pytest.mark.parametrize("poly", [SQUARE, [[0, 0], [6, 0], [6, 2], [2, 2], [2, 6], [0, 6]],
                                  [[-1.3, 0.2], [4.7, 0.1], [3.9, 3.3], [0.4, 2.9]]])
def test_translated_polygon_meshes_alike(poly):
    P = np.asarray(poly, float)
    a, ma = B(polygon=P.tolist(), target_vertices=300)
    for off in (100.0, 12.345, -7.77):
        b, mb = B(polygon=(P + off).tolist(), target_vertices=300)
        assert np.array_equal(a["mesh"]["F"], b["mesh"]["F"])  # the same triangles, not merely as many
        assert np.allclose(b["mesh"]["V"][:, :2] - off, a["mesh"]["V"][:, :2], rtol=0, atol=1e-12 * (1 + abs(off)))
        assert mb["area_m2"] == pytest.approx(ma["area_m2"], rel=1e-12)
