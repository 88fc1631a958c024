"""Printable solid: watertight union, genus = independent cycles, volume vs the closed form, STL/3MF readable."""
from __future__ import annotations

import io

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("manifold3d")

from nodegraph.errors import NodeError
from nodegraph.testing import run_node
from nodes.geometry.frames import rot_z_to
from nodes.solids import (
    Solids,
    analytic_assumptions,
    analytic_union_volume,
    node_radii,
    structure_solid,
)
from viewer import samples


def _polygon_gap(n):
    """Relative area deficit of the inscribed regular n-gon: n/(2 pi) sin(2 pi / n) - 1 ~ -2 pi^2 / (3 n^2)."""
    return n / (2 * np.pi) * np.sin(2 * np.pi / n) - 1


def test_rotation_takes_z_to_axis():
    rng = np.random.default_rng(0)
    d = np.vstack([rng.normal(size=(50, 3)), [[0, 0, 1], [0, 0, -1], [1e-10, 0, -1]]])
    d /= np.linalg.norm(d, axis=1)[:, None]
    R = rot_z_to(d)
    assert np.abs(R[:, :, 2] - d).max() < 1e-12
    assert np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max() < 1e-12
    assert np.allclose(np.linalg.det(R), 1.0)


def test_single_member_matches_closed_form():
    # one tube of radius r and length l between two spheres of radius R = 2 r
    r, l = 0.05, 1.0
    V = np.array([[0.0, 0, 0], [0.6, 0.3, 0.742]])
    V[1] *= l / np.linalg.norm(V[1])
    E = np.array([[0, 1]])
    Rn = node_radii(2, E, np.array([r]), 2.0)
    exact = 2 * 4 / 3 * np.pi * (2 * r) ** 3 + np.pi * r**2 * l - 2 * 2 / 3 * np.pi * ((2 * r) ** 3 - (3 * r**2) ** 1.5)
    assert analytic_union_volume(V, E, np.array([r]), Rn) == pytest.approx(exact, rel=1e-12)
    U, _ = structure_solid(V, E, np.array([r]), segments=128, node_sphere_factor=2.0)
    gap = U.volume() / exact - 1
    assert -3 * abs(_polygon_gap(128)) < gap < 0  # polygonization only, inscribed (inside)


def test_grid_solid_watertight_genus_and_volume_convergence():
    s = samples.sample_structure(3)
    z = samples.sample_sizing(s)
    gaps = {}
    for seg in (16, 32, 64):
        _, met = run_node(Solids, inputs={"structure": s, "sizing": z},
                          params={"segments": seg, "node_sphere_factor": 2.0})
        assert met["watertight"] and met["analytic_exact"]
        # a connected frame's surface has genus = independent cycles = m - nv + 1
        assert met["genus"] == len(s["edges"]) - len(s["V"]) + 1 == 4
        gaps[seg] = met["volume_gap_rel"]
    for seg, g in gaps.items():
        assert g < 0 and abs(g) < 1.5 * abs(_polygon_gap(seg)), (seg, g)
    assert 3.0 < gaps[16] / gaps[32] < 5.0 and 3.0 < gaps[32] / gaps[64] < 5.0  # ~ 1/segments^2
    # steel volume sum(A l) is reported beside the (solid-tube) model volume
    L = np.linalg.norm(s["V"][s["edges"][:, 1]] - s["V"][s["edges"][:, 0]], axis=1)
    assert met["sum_A_l_m3"] == pytest.approx(float(np.sum(z["area"] * L)))
    assert met["sum_A_l_m3"] < met["solid_volume_m3"]


def test_stl_and_3mf_are_readable_and_scaled(tmp_path):
    s = samples.sample_structure(3)
    z = samples.sample_sizing(s)
    k = 50.0
    out, met = run_node(Solids, inputs={"structure": s, "sizing": z},
                        params={"print_scale": k, "segments": 16, "basename": "dome"})
    assert out["stl"]["name"] == "dome.stl" and out["threemf"]["name"] == "dome.3mf"
    vol_mm3 = met["solid_volume_m3"] * (1000.0 / k) ** 3
    for key, ftype in (("stl", "stl"), ("threemf", "3mf")):
        data = out[key]["data"].tobytes()
        (tmp_path / out[key]["name"]).write_bytes(data)
        tm = trimesh.load(io.BytesIO(data), file_type=ftype, force="mesh")
        tm.merge_vertices()
        assert tm.is_watertight, key
        assert tm.volume == pytest.approx(vol_mm3, rel=1e-4), key
    import zipfile

    model = zipfile.ZipFile(io.BytesIO(out["threemf"]["data"].tobytes())).read("3D/3dmodel.model").decode()
    assert 'unit="millimeter"' in model
    # printed bounding box = node spheres' extent in x, y scaled to mm (spheres stick out at the corners)
    Rn = node_radii(len(s["V"]), s["edges"], z["outer_diameter"] / 2, 1.5)
    for ax in (0, 1):
        ext_mm = (np.max(s["V"][:, ax] + Rn) - np.min(s["V"][:, ax] - Rn)) * 1000 / k
        assert met["printed_size_mm"][ax] == pytest.approx(ext_mm, rel=2e-3)


def test_files_are_deterministic():
    s = samples.sample_structure(3)
    a, _ = run_node(Solids, inputs={"structure": s}, params={"segments": 8})
    b, _ = run_node(Solids, inputs={"structure": s}, params={"segments": 8})
    for key in ("stl", "threemf"):
        assert a[key]["data"].tobytes() == b[key]["data"].tobytes(), key


def test_min_printed_diameter_thickens_members():
    s = samples.sample_structure(3)
    z = samples.sample_sizing(s)
    _, met = run_node(Solids, inputs={"structure": s, "sizing": z},
                      params={"print_scale": 200.0, "min_printed_diameter": 1.0, "segments": 12})
    assert met["min_printed_diameter_mm"] == pytest.approx(1.0)
    assert met["members_thickened"] == int(np.sum(z["outer_diameter"] * 1000 / 200 < 1.0)) > 0


def test_without_sizing_and_errors():
    s = samples.sample_structure(3)
    _, met = run_node(Solids, inputs={"structure": s}, params={"default_radius": 0.04, "segments": 12})
    L = np.linalg.norm(s["V"][s["edges"][:, 1]] - s["V"][s["edges"][:, 0]], axis=1)
    assert met["sum_A_l_m3"] == pytest.approx(np.pi * 0.04**2 * L.sum())
    assert met["watertight"]
    with pytest.raises(NodeError):
        run_node(Solids, inputs={"structure": s}, params={"basename": "a/b"})
    bad = dict(s, edges=np.array([[0, 0]]))
    with pytest.raises(NodeError):
        run_node(Solids, inputs={"structure": bad})


def test_assumption_margins_detect_sharp_angles():
    # two members at 30 degrees: overlap reaches r / sin(15 deg) = 3.9 r from the node
    r = 0.05
    V = np.array([[0.0, 0, 0], [1, 0, 0], [np.cos(np.pi / 6), np.sin(np.pi / 6), 0]])
    E = np.array([[0, 1], [0, 2]])
    rad = np.array([r, r])
    ok = analytic_assumptions(V, E, rad, node_radii(3, E, rad, 4.0))
    bad = analytic_assumptions(V, E, rad, node_radii(3, E, rad, 1.5))
    assert ok["angle_margin_m"] > 0 > bad["angle_margin_m"]
    assert bad["angle_margin_m"] == pytest.approx(1.5 * r * np.sin(np.pi / 12) - r)
