"""CrossField: lifted principal directions, smoothing, signed singularity index (nodes/quad/crossfield.py)."""
from __future__ import annotations

import igl
import numpy as np
import pytest

from nodegraph.testing import run_node
from nodes.quad.crossfield import CrossFieldOptions, cross_field, wrap
from nodes.quad.node import CrossField
from nodes.quad.synthetic import make_case, principal_directions


def _cf(rec, **kw):
    return cross_field(rec["V"], rec["F"], rec["dir1"], rec["sigma1"], rec["sigma2"], rec["boundary_vertex"],
                       CrossFieldOptions(**kw))


def test_principal_directions_generalized_eigenproblem():
    rng = np.random.default_rng(1)
    n = 50
    A = rng.normal(size=(n, 2, 2))
    H = A + np.swapaxes(A, 1, 2)
    g = rng.normal(scale=0.5, size=(n, 2))
    lam, a_small, a_large = principal_directions(H, g)
    Ifund = np.empty((n, 2, 2))
    Ifund[:, 0, 0] = 1 + g[:, 0] ** 2
    Ifund[:, 1, 1] = 1 + g[:, 1] ** 2
    Ifund[:, 0, 1] = Ifund[:, 1, 0] = g[:, 0] * g[:, 1]
    for a, l in ((a_small, lam[:, 0]), (a_large, lam[:, 1])):
        ab = a[:, :2]
        res = np.einsum("nij,nj->ni", H, ab) - l[:, None] * np.einsum("nij,nj->ni", Ifund, ab)
        assert np.abs(res).max() < 1e-10
        # lifted onto the tangent plane of z = s: third component = grad s . abar
        assert np.allclose(a[:, 2], np.sum(g * ab, 1), atol=1e-12)
        assert np.allclose(np.linalg.norm(a, axis=1), 1)
    # orthogonal in 3D because abar1^T I abar2 = 0
    assert np.abs(np.sum(a_small * a_large, 1)).max() < 1e-10


@pytest.mark.parametrize("field,expected", [("star", -2), ("lemon", 2), ("regular", 0)])
def test_hessian_isotropic_point_index(field, expected):
    rec, _, _ = make_case(field, "flat", target_vertices=1200)
    cf = _cf(rec)
    k = cf["singular_index"]
    assert int(k.sum()) == expected
    assert np.all(np.sign(k) == np.sign(expected))
    if expected:
        # all near the isotropic point at the origin
        assert np.linalg.norm(cf["singular_positions"][:, :2], axis=1).max() < 0.4


def test_designed_quarter_singularities_located_and_match_libigl():
    centers, idx = [(-1.0, -1.0), (1.0, 1.0)], [1, -1]
    rec, _, _ = make_case("designed", "saddle", target_vertices=1500, designed=(centers, idx))
    cf = _cf(rec)
    pos = cf["singular_positions"][:, :2]
    assert sorted(cf["singular_index"].tolist()) == [-1, 1]
    for c, k in zip(centers, idx):
        i = np.argmin(np.linalg.norm(pos - c, axis=1))
        assert np.linalg.norm(pos[i] - c) < 0.25
        assert cf["singular_index"][i] == k
    # independent check: libigl's mod-4 index after combing
    P1c, P2c = igl.comb_cross_field(cf["V"], cf["F"], np.ascontiguousarray(cf["d1"]), np.ascontiguousarray(cf["d2"]))
    mm = igl.cross_field_mismatch(cf["V"], cf["F"], P1c, P2c, True)
    isS, ind = igl.find_cross_field_singularities(cf["V"], cf["F"], mm)
    lib = {int(v): int(ind[v]) for v in np.nonzero(isS)[0] if not rec["boundary_vertex"][v]}
    mine = dict(zip(cf["singular_vertices"].tolist(), (cf["singular_index"] % 4).tolist()))
    assert lib == mine


def test_face_cross_is_tangent_orthonormal_on_curved_surface():
    rec, _, _ = make_case("star", "saddle", target_vertices=1000)
    cf = _cf(rec)
    _, _, N = igl.local_basis(cf["V"], cf["F"])
    assert np.abs(np.sum(cf["d1"] * N, 1)).max() < 1e-12
    assert np.abs(np.sum(cf["d1"] * cf["d2"], 1)).max() < 1e-12
    assert np.allclose(np.linalg.norm(cf["d1"], axis=1), 1)


def _angle_to_vertex_field(cf, rec):
    """Per face: angle (deg) between the face cross and the (exact) cross of its first vertex."""
    B1, B2, _ = igl.local_basis(cf["V"], cf["F"])
    d = rec["dir1"][cf["F"][:, 0]]
    th_v = np.arctan2(np.sum(d * B2, 1), np.sum(d * B1, 1))
    return np.degrees(np.abs(wrap(4 * (cf["theta"] - th_v))) / 4)


def test_smoothing_keeps_smooth_field_and_removes_noise():
    clean, _, _ = make_case("regular", "dome", target_vertices=1500)
    cf = _cf(clean)
    dev = _angle_to_vertex_field(cf, clean)
    assert np.median(dev) < 0.5 and len(cf["singular_index"]) == 0
    noisy, _, _ = make_case("regular", "dome", target_vertices=1500, noise_deg=30.0, seed=3)
    raw = _cf(noisy, smoothing=1e4)  # almost no smoothing: noise makes singularity dipoles
    sm = _cf(noisy, smoothing=0.05)
    assert len(raw["singular_index"]) > 20
    # mostly dipoles: the net index inside equals the field's winding along the (noisy) boundary, which the
    # clean field has 0 of and the noise can shift by at most a quarter turn on this mesh
    assert abs(int(raw["singular_index"].sum())) <= 1
    assert len(sm["singular_index"]) == 0
    # smoothed noisy field is close to the clean field (uniform noise of +-30 deg per vertex)
    d_sm = np.degrees(np.abs(wrap(4 * (sm["theta"] - cf["theta"]))) / 4)
    assert np.mean(d_sm) < 3.0


def test_align_boundary():
    rec, _, _ = make_case("designed", "flat", target_vertices=1200, designed=([(0.3, 0.2)], [1]))
    cf = _cf(rec, align_boundary=True)
    F, V = cf["F"], cf["V"]
    TT, _ = igl.triangle_triangle_adjacency(F)
    f, k = np.nonzero(TT < 0)
    e = V[F[f, (k + 1) % 3]] - V[F[f, k]]
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    c = np.maximum(np.abs(np.sum(e * cf["d1"][f], 1)), np.abs(np.sum(e * cf["d2"][f], 1)))
    ang = np.degrees(np.arccos(np.clip(c, -1, 1)))
    # faces with one boundary edge follow it (corner faces with two edges are a compromise)
    single = np.bincount(f, minlength=len(F))[f] == 1
    assert np.median(ang[single]) < 1.0
    unaligned = _cf(rec, align_boundary=False)
    c0 = np.maximum(np.abs(np.sum(e * unaligned["d1"][f], 1)), np.abs(np.sum(e * unaligned["d2"][f], 1)))
    assert np.median(np.degrees(np.arccos(np.clip(c0, -1, 1)))[single]) > 5.0


def test_crossfield_node():
    rec, _, _ = make_case("lemon", "saddle", target_vertices=800)
    out, m = run_node(CrossField, inputs={"field": rec}, params={"smoothing": 0.05})
    cross = out["cross"]
    assert cross["d1"].shape == (len(rec["F"]), 3)
    assert cross["singular_vertices"].dtype == np.int64 and cross["singular_index"].dtype == np.int64
    assert m["index_sum_quarters"] == 2 and m["n_positive"] == m["n_singularities"]
