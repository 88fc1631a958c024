"""Welding of collapsed members (nodes/planarize/weld.py): a member of zero length is removed, its two
vertices merged, and the welded structure is re-verified by the independent equilibrium code."""
import numpy as np

from nodes.planarize import planarize
from nodes.planarize.synthetic import barrel_case
from nodes.planarize.weld import weld_collapsed_members
from nodes.planarize_check import equilibrium_residuals


def _planarized():
    V, fv, fo, bnd, vs, B = barrel_case(nx=6, bump=0.0)
    return planarize(V, fv, fo, boundary_vertex=bnd, vertex_support=vs, polygon=B["polygon"], polygon_z=B["z"])


def _split_vertex(out, v, f_new=1.0e3, eps=1e-9):
    """A copy of ``out`` where free vertex v is split in two coincident vertices v, v' joined by a member of
    length eps * L with an arbitrary axial force: the faces after the first one around v (in face order)
    and their members move to v'. The split structure is NOT in equilibrium at v and v'."""
    V, E = out["V"].copy(), out["edges"].copy()
    fv, fo = out["face_vertices"].copy(), out["face_offsets"].copy()
    n = len(V)
    L = out["info"]["mean_edge_length_m"]
    faces = [f for f in range(len(fo) - 1) if v in fv[fo[f]:fo[f + 1]]]
    moved = faces[1:]
    nbrs = set()
    for f in moved:
        c = np.arange(fo[f], fo[f + 1])
        nbrs |= set(fv[c].tolist())
        fv[c[fv[c] == v]] = n
    nbrs -= {v}
    keep_first = set(fv[fo[faces[0]]:fo[faces[0] + 1]].tolist())
    for k, (a, b) in enumerate(E):   # members of the moved faces that are not members of the kept face
        o = b if a == v else a if b == v else None
        if o is not None and o in nbrs and o not in keep_first:
            E[k] = (n, o) if a == v else (o, n)
    Vs = np.vstack([V, V[v] + [eps * L, 0.0, 0.0]])
    Es = np.vstack([E, [v, n]])
    ax = np.r_[out["axial_force"], f_new]
    load = np.vstack([out["vertex_load"], np.zeros(3)])
    sup = np.r_[out["supported"], False]
    R = equilibrium_residuals(Vs, Es, ax, load)
    info = dict(out["info"], n_collapsed_members=1)
    lengths = np.linalg.norm(Vs[Es[:, 1]] - Vs[Es[:, 0]], axis=1)
    split = dict(out, V=Vs, edges=Es, axial_force=ax, force_density=ax / lengths,
                 vertex_load=load, supported=sup, free=~sup, face_vertices=fv, face_offsets=fo, info=info,
                 residual=np.where(~sup, np.linalg.norm(R, axis=1), 0.0), reaction=np.where(sup[:, None], -R, 0.0))
    return split, n


def test_weld_restores_the_equilibrium_that_a_collapsed_member_hides():
    out = _planarized()
    total = out["info"]["total_load_n"]
    assert out["info"]["equilibrium_residual_rel_max"] < 1e-6
    v = int(np.flatnonzero(out["free"])[len(np.flatnonzero(out["free"])) // 2])
    split, vnew = _split_vertex(out, v)
    assert split["residual"][[v, vnew]].max() > 1e-3 * total      # the split state is out of balance
    w = weld_collapsed_members(split)
    assert w["info"]["n_welded_members"] == 1
    assert len(w["V"]) == len(out["V"]) and len(w["edges"]) == len(out["edges"])
    assert w["vertex_map"][vnew] == w["vertex_map"][v]
    # the same structure as before the split: members, faces, forces
    assert np.array_equal(np.unique(np.sort(w["edges"], 1), axis=0), np.unique(np.sort(out["edges"], 1), axis=0))
    assert np.array_equal(w["face_offsets"], out["face_offsets"])
    assert np.array_equal(w["face_vertices"], out["face_vertices"])
    # independent re-verification: in equilibrium again (the zero-length member's force cancels at the merged vertex)
    R = equilibrium_residuals(w["V"], w["edges"], w["axial_force"], w["vertex_load"])
    assert np.linalg.norm(R, axis=1)[w["free"]].max() < 1e-6 * total
    assert w["info"]["equilibrium_residual_rel_max"] < 1e-6
    assert w["info"]["n_collapsed_members"] == 0


def test_weld_merges_duplicate_members_and_drops_repeated_face_corners():
    out = _planarized()
    # collapse a whole free interior member (a, b): move b onto a; the two faces on that member become
    # triangles, their other members at b become duplicates of those at a only if they share ends (not here)
    free = out["free"]
    E = out["edges"]
    fv, fo = out["face_vertices"], out["face_offsets"]
    nxt = np.arange(len(fv)) + 1
    nxt[fo[1:] - 1] = fo[:-1]
    sides = np.sort(np.c_[fv, fv[nxt]], axis=1)
    pair, count = np.unique(sides, axis=0, return_counts=True)
    inner = {tuple(p) for p in pair[count == 2].tolist()}
    k = next(i for i, e in enumerate(np.sort(E, 1).tolist()) if tuple(e) in inner and free[e[0]] and free[e[1]])
    a, b = E[k]
    col = dict(out, V=out["V"].copy())
    col["V"][b] = col["V"][a]
    w = weld_collapsed_members(col)
    assert w["info"]["n_welded_members"] == 1
    assert len(w["V"]) == len(out["V"]) - 1 and len(w["edges"]) == len(E) - 1
    deg_in, deg_out = np.diff(out["face_offsets"]), np.diff(w["face_offsets"])
    assert len(deg_out) == len(deg_in) and int((deg_in - deg_out).sum()) == 2   # two quads became triangles
    fv, fo = w["face_vertices"], w["face_offsets"]
    nxt = np.arange(len(fv)) + 1
    nxt[fo[1:] - 1] = fo[:-1]
    assert np.all(fv != fv[nxt])                                               # no repeated corners
    assert w["info"]["n_vertices"] == len(w["V"]) and w["info"]["n_members"] == len(w["edges"])


def test_nothing_to_weld_is_the_identity():
    out = _planarized()
    w = weld_collapsed_members(out)
    assert w["info"]["n_welded_members"] == 0 and np.array_equal(w["vertex_map"], np.arange(len(out["V"])))
    assert w["V"] is out["V"] and w["edges"] is out["edges"]
