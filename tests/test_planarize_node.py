"""Planarize node reports: the Hausdorff deviation without a design field (after welding renumbers the
vertices) and the warning of a result that is not accepted (issue 17)."""
import re

import numpy as np

from nodegraph.testing import run_node
from nodes.planarize import Planarize
from nodes.planarize.core import ACCEPT
from nodes.planarize.synthetic import barrel_case, polymesh
from nodes.planarize.topology import fan_triangulate, poly_topology
from nodes.planarize_check import hausdorff_distance


def _barrel_with_doubled_support_vertex(nx=6, eps_rel=1e-9):
    """The planar barrel (bump 0, already in equilibrium up to Planarize's polish) with one fixed support
    vertex v on x = 0 doubled: a new vertex 0 at eps along the support, joined to v by a member of length
    eps (the face below becomes a pentagon with that side, the face above takes the new vertex). Held by
    ``fixed_vertices`` (the two ends), Planarize keeps that member collapsed and the weld merges it again,
    renumbering every vertex after the new one. Returns the mesh arrays, the Boundary and the two ends."""
    V, fv, fo, bnd, vs, B = barrel_case(nx=nx, bump=0.0)
    n1 = nx + 1
    v = 3 * n1                                    # idx(0, 3): on x = 0, y = 5 m, not a corner
    L = 10.0 / nx
    fv = fv.reshape(-1, 4) + 1                    # shift: the new vertex is 0
    v1 = v + 1
    f_below, f_above = 2 * nx, 3 * nx             # faces (0, 2) and (0, 3)
    faces = [list(f) for f in fv]
    # face (0, 2): idx(0,2), idx(1,2), idx(1,3), v  ->  idx(0,2), idx(1,2), idx(1,3), new, v
    k = faces[f_below].index(v1)
    faces[f_below] = faces[f_below][:k] + [0] + faces[f_below][k:]
    # face (0, 3): v, idx(1,3), idx(1,4), idx(0,4)  ->  new, idx(1,3), idx(1,4), idx(0,4)
    faces[f_above] = [0 if c == v1 else c for c in faces[f_above]]
    fvn = np.concatenate([np.asarray(f, np.int64) for f in faces])
    fon = np.r_[0, np.cumsum([len(f) for f in faces])].astype(np.int64)
    Vn = np.vstack([V[v] + [0.0, eps_rel * L, 0.0], V])
    return Vn, fvn, fon, np.r_[True, bnd], np.r_[np.int8(2), vs], B, [0, v1]


def test_hausdorff_without_field_uses_the_input_numbering_after_welding():
    V, fv, fo, bnd, vs, B, ends = _barrel_with_doubled_support_vertex()
    outs, metrics = run_node(Planarize, inputs={"mesh": polymesh(V, fv, fo, bnd, vs), "boundary": B},
                             params={"fixed_vertices": ends})
    S = outs["structure"]
    assert metrics["n_welded_members"] == 1 and len(S["V"]) == len(V) - 1
    # independent: output faces against the input mesh with its own faces
    T_out = fan_triangulate(poly_topology(S["face_vertices"], S["face_offsets"], len(S["V"])))
    T_in = fan_triangulate(poly_topology(fv, fo, len(V)))
    h = hausdorff_distance(S["V"], T_out, V, T_in)
    assert metrics["hausdorff_m"] == h
    # a few cm (the parabolic barrel is not quite funicular for these loads), while the welded faces read
    # with the input's numbering (vertex i of the output is vertex i + 1 of the input) are a member length off
    L = metrics["mean_edge_length_m"]
    assert h < 0.02 * L, h
    wrong = hausdorff_distance(S["V"], T_out, V, T_out)
    assert wrong > 0.3 * L, wrong
    assert metrics["hausdorff_rel_span"] == h / B["span"]


def test_not_accepted_result_warns_with_the_missed_targets():
    V, fv, fo, bnd, vs, B = barrel_case(nx=6, bump=0.3)
    params = {"robust": False, "nearest_iterations": 0, "polish_iterations": 0}
    outs, metrics = run_node(Planarize, inputs={"mesh": polymesh(V, fv, fo, bnd, vs), "boundary": B}, params=params)
    assert metrics["accepted"] is False and metrics["meets_targets"] is False
    assert len(metrics["warnings"]) == 1
    w = metrics["warnings"][0]
    assert "accepted=false" in w and "meets_targets=false" in w
    # every missed target is named with the value the metrics report and its limit
    missed = [k for k, lim in ACCEPT.items() if metrics[k] > lim]
    assert missed
    for k in missed:
        m = re.search(rf"{k} ([0-9.e+-]+) > ([0-9.e+-]+)", w)
        assert m, (k, w)
        assert float(m.group(1)) == float(f"{metrics[k]:.3g}") and float(m.group(2)) == ACCEPT[k]
    for k in set(ACCEPT) - set(missed):
        assert f"{k} " not in w
    assert "constraint RMS of family" in w


def test_accepted_result_does_not_warn():
    V, fv, fo, bnd, vs, B = barrel_case(nx=6, bump=0.03)
    _, metrics = run_node(Planarize, inputs={"mesh": polymesh(V, fv, fo, bnd, vs), "boundary": B})
    assert metrics["accepted"] and metrics["meets_targets"]
    assert metrics.get("warnings", []) == []
