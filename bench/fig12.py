"""Fig. 12 of Kilian et al. 2017 ("Effectiveness"): structures from stress-optimized meshes (A) against
structures from meshes obtained another way (B), same boundary, same loads, same sizing rules.

    .venv/bin/python bench/fig12.py   (from the repository root) [--cases shell_square,rect_fixed,...]
                                      [--angles 0,30,45] [--no-remesh] [--no-curvature] [--dump DIR]

Boundaries: graphs/<case>.json (polygon, heights, supports, target_vertices) or EXTRA_CASES below
(rect_fixed: 24 m x 16 m, fixed z = 0 all round). Per boundary:

* A, the full pipeline: BoundaryInput -> optimize_shell (section 4.1) -> cross_field -> quad_extract;
* B, the baselines (nodes.oracle.baseline) on the thin-plate-fair surface over the same triangulation with
  the same supported heights and the same planform mean height as A's design surface (a flat boundary would
  otherwise give a flat surface): a regular square grid of A's edge length clipped to the boundary at each
  angle of --angles (0 deg: parallel to polygon edge 0), pymeshlab isotropic remeshing + triangle pairing, and
  a QuadExtract mesh along the fair surface's principal curvature lines (the classic route to planar quads);
  all three with the corner ears cut (nodes.oracle.baseline.cut_fixed_corner_ears: a face holding a polygon
  corner between two fixed-height vertices is split into that triangle and the rest, as A's meshes meet such
  corners; otherwise its plane is prescribed by three fixed points and planarization cannot converge there);
* both: planarize (planar faces + exact equilibrium, Tang et al. 2014 as in the paper), then the
  iterative MemberSizing (``size_iterative`` with its defaults: CHS S355, EC3 member checks with flexural
  buckling, pinned supports, rigid joints) with (i) stress only (no SLS limit) and (ii) stress + displacement
  <= span/300, both with the full design of docs/structural.md: the EN 1990 combinations (ULS 1.35 G + 1.5 Q
  with Q on the full plan and on each half, G = panels + members' self-weight, Q = the further area load;
  SLS G + Q), linear buckling per ULS combination with min_alpha_cr 3, second-order forces (consistent
  moderate-rotation model) with the span/300 imperfection in each combination's first mode where
  alpha_cr < 10, the member checks on those forces in every ULS combination; then frame_check (axial
  energy fraction of the standard load case).

Protocol (fixed before the run of docs/benchmarks.md § Issue 7): the headline mass is (ii), the sized
structure's total steel mass after the stability design; a structure whose design did not converge
(MemberSizing ``converged`` false: some utilization > 1, the SLS limit or alpha_cr < 3 left) has no
comparable mass and its pairs are not counted. Also printed and in the JSON line: the same ratio with the
first-order design (MemberSizing's ``mass_first_order_kg`` of (ii): the same ULS/SLS combinations,
first-order forces, before the stability rounds), stress only (i), and the diagnostic without flexural
buckling (L_cr = 1 um, chi = 1, first-order: ``stability=False``).

Loads, identical everywhere (all per SURFACE area, acting in -z): panels 500 N/m^2 + further area load
1000 N/m^2. Form finding: optimize_shell(panel_load_n_per_m2=500, area_load_n_per_m2=1000,
area_load_reference="surface", include_member_weight=True: the paper's fully stressed member weight);
planarize: panel_load=500, area_load=1000 per face area and a member weight w (N/m) equal to the structure's
own sized weight per metre (start 20 N/m; planarize and size again once from the unplanarized mesh with the
sized weight when it differs by more than 10%); FEM: 1500 N/m^2 per face area + the real section weights.

Checks printed per structure, computed here with code separate from the planarizer: planarity (quads:
distance of the diagonals / mean edge length, nodes.quad.metrics; n-gons: max distance to the
least-squares plane / mean edge length) and the equilibrium residual at every free vertex, with the loads
lumped again here (nodes.fem.vertex_area_loads for the faces, w l / 2 per member end), relative to the
total load; the median angle between B's interior members and A's stress cross field; the largest vertical
distance of the planarized structure from its design surface over the surface's rise.

Which B counts in the headline ratio (rules fixed in the constants below): A and B have planarity max < 0.5 %,
mean < 0.1 % and residual < MAX_RESIDUAL_COUNTED; A's shell optimization reached max RMS < 0.01; neither was
moved off its design surface by more than MAX_SURFACE_DEVIATION x rise (planarization may otherwise end on an
unrelated structure with MN forces); B does not follow A's stress field (median misalignment > MISALIGNED_DEG).
Everything is printed, counted or not.

Also printed: the distribution of the counted ratios per boundary and per B kind (stress + displacement,
stress only, sum |f| l), the same ratios with the sizing loops run without flexural buckling (diagnostic:
L_cr = 1 um, chi = 1; the headline keeps EN 1993-1-1 6.3.1 as the issue asks), A's stress isotropy
(area-weighted median of min/max principal membrane stress) and the mass share of buckling-governed members
(chi < 0.5).

Last line: {"bench": "fig12", "min_mass_ratio": ..., "min_axial_energy_fraction": ..., ...}: the smallest
mass(B)/mass(A) after stress + displacement sizing over the counted B of every boundary and kind, and the
smallest axial energy share over A and the counted B (both sizing levels); further keys: the same minimum
stress-only, per B kind, without buckling and for sum |f| l, the median, A's minimum axial energy share and
the number of counted pairs.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from nodes.boundary import make_boundary, triangulate_domain
from nodes.fem import frame_check, vertex_area_loads
from nodes.formstress.shell import ShellOptions, optimize_shell
from nodes.geometry.mesh import vertex_areas
from nodes.oracle.baseline import (
    curvature_quad_mesh,
    fair_surface,
    grid_quad_mesh,
    planform_mean_height,
    remeshed_quad_mesh,
    thin_plate_energy,
)
from nodes.planarize.core import PlanarizeOptions, planarize
from nodes.planarize_check import load_path
from nodes.quad import metrics as QM
from nodes.quad.crossfield import cross_field
from nodes.quad.extract import lift_to_surface
from nodes.quad.quadmesh import QuadExtractOptions, quad_extract
from nodes.sections import buckling_reduction, chs_properties
from nodes.sizing import MemberSizingOptions, catalogue_for, size_iterative

G = 9.81
PANEL, AREA = 500.0, 1000.0          # N/m^2 per surface area
# m, as the FEM docs' runs
EDGE = {"shell_square": 1.25, "rect_fixed": 1.25, "shell_rect_two_edges": 1.5, "shell_freeform": 1.5}
#: guided projection steps of optimize_shell: the free-form planform needs more than 40 to reach max RMS < 0.01
SHELL_ITERATIONS = {"shell_freeform": 80}
#: a B mesh whose interior members deviate from A's stress cross field by at most this (median) "follows" it
MISALIGNED_DEG = 10.0
#: residual (relative to the total load) up to which a structure counts in the comparison; the Planarize issue's
#: stricter target 1e-6 is reported separately ("meets targets" column)
MAX_RESIDUAL_COUNTED = 1e-4
#: a structure counts only if planarization kept it within this fraction of the rise of its design surface
MAX_SURFACE_DEVIATION = 0.2
LIGHTEST = float(catalogue_for("S355")["mass_per_m"].min())   # kg/m, CHS 21.3x2.0
W0 = 20.0                            # N/m, first guess of the member weight in planarize


#: boundaries of this bench that are not example graphs (BoundaryInput params)
EXTRA_CASES = {
    "rect_fixed": {"polygon": [[0, 0], [24, 0], [24, 16], [0, 16]], "z": 0.0, "support": "fixed",
                   "target_vertices": 1100},
}


def load_case(name):
    if name in EXTRA_CASES:
        bp = EXTRA_CASES[name]
    else:
        path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "graphs", f"{name}.json")
        with open(path) as fh:
            bp = json.load(fh)["nodes"]["boundary"]["params"]
    b = make_boundary(bp["polygon"], z=bp["z"], support=bp["support"])
    return b, triangulate_domain(b, target_vertices=bp["target_vertices"])


def independent_checks(p, w):
    """Planarity and free-vertex equilibrium recomputed from the planarized geometry and forces (module doc)."""
    V, E, N = p["V"], p["edges"], p["axial_force"]
    fv, fo = p["face_vertices"], p["face_offsets"]
    deg = np.diff(fo)
    plan = QM.planarity(V, fv, fo)
    for f in np.flatnonzero(deg >= 5):
        Pf = V[fv[fo[f]:fo[f + 1]]]
        C = Pf - Pf.mean(0)
        plan[f] = np.abs(C @ np.linalg.svd(C)[2][-1]).max() / np.linalg.norm(np.roll(Pf, -1, 0) - Pf, axis=1).mean()
    pl = plan[deg >= 4]
    n = len(V)
    d = V[E[:, 1]] - V[E[:, 0]]
    ell = np.linalg.norm(d, axis=1)
    u = d / ell[:, None]
    R = np.zeros((n, 3))
    for c in range(3):   # member forces on their ends (tension pulls the ends together)
        R[:, c] += np.bincount(E[:, 0], N * u[:, c], n) - np.bincount(E[:, 1], N * u[:, c], n)
    area_z = vertex_area_loads(V, fv, fo, PANEL + AREA)               # N, vertical (negative: downwards)
    weight = np.bincount(E.ravel(), np.repeat(0.5 * w * ell, 2), n)    # N, members' self-weight per vertex
    P = np.zeros((n, 3))
    P[:, 2] = area_z - weight
    R += P
    free = ~np.asarray(p["supported"], bool)
    res = np.linalg.norm(R, axis=1)[free].max() / (np.abs(area_z) + weight).sum()
    return {"planarity_max": float(pl.max()), "planarity_mean": float(pl.mean()), "eq_res_rel": float(res),
            "sum_fl": float(np.sum(np.abs(N) * ell)), "length": float(ell.sum()),
            "load_path": load_path(V, E, N, P, p["supported"])}


CASE = ""
DUMP_DIR = None    # --dump DIR: save every planarize input (for reproducing a planarization outside the bench)


def build_structure(mesh, boundary, design, w, label=""):
    if DUMP_DIR:
        os.makedirs(DUMP_DIR, exist_ok=True)
        name = f"{CASE}_" + label.replace(" ", "_").replace("(", "").replace(")", "") + f"_w{w:.1f}.npz"
        np.savez(os.path.join(DUMP_DIR, name), V=mesh["V"],
                 face_vertices=mesh["face_vertices"], face_offsets=mesh["face_offsets"],
                 boundary_vertex=mesh["boundary_vertex"], vertex_support=mesh["vertex_support"],
                 polygon_corner=mesh["polygon_corner"], polygon=boundary["polygon"], polygon_z=boundary["z"],
                 design_V=design["V"], design_F=design["F"], panel_load=PANEL, area_load=AREA, member_weight=w)
    p = planarize(mesh["V"], mesh["face_vertices"], mesh["face_offsets"], boundary_vertex=mesh["boundary_vertex"],
                  vertex_support=mesh["vertex_support"], polygon=boundary["polygon"], polygon_z=boundary["z"],
                  polygon_corner=mesh.get("polygon_corner"), design_V=design["V"], design_F=design["F"],
                  opts=PlanarizeOptions(panel_load_n_per_m2=PANEL, area_load_n_per_m2=AREA, member_weight_n_per_m=w))
    s = {k: p[k] for k in ("V", "edges", "axial_force", "force_density", "vertex_load", "residual", "planarity",
                           "supported", "face_vertices", "face_offsets")}
    s["vertex_support"] = np.asarray(mesh["vertex_support"], np.int8)
    s["area_load_n_per_m2"] = PANEL + AREA
    s["panel_load_n_per_m2"] = PANEL      # permanent (G); the further area load is variable (Q)
    return p, s


def evaluate(label, mesh, boundary, design, cross):
    """Planarize, size (stress; stress + displacement), check; member weight iterated once (module doc).
    ``cross``: A's stress cross field, for the members' misalignment with the stress directions."""
    t0 = time.perf_counter()
    w = W0
    for attempt in range(2):
        p, s = build_structure(mesh, boundary, design, w, label)
        chk = independent_checks(p, w)
        # limit = 1e9 span: stress (+ stability) only
        st = size_iterative(s, MemberSizingOptions(displacement_limit_ratio=1e-9))
        sd = size_iterative(s)                                       # + displacement <= span / 300
        w_sized = sd["total_mass_kg"] * G / chk["length"]
        if attempt == 1 or abs(w_sized - w) <= 0.1 * w:
            break
        w = w_sized
    r_st, r_sd = frame_check(s, st), frame_check(s, sd)
    # diagnostic (not in the headline): the same loops without flexural buckling (L_cr = 1 um gives chi = 1),
    # the literal reading of "maximum allowable stresses", to measure how much buckling compresses the ratio
    nb_st = size_iterative(s, MemberSizingOptions(displacement_limit_ratio=1e-9, buckling_length=1e-6, stability=False))
    nb_sd = size_iterative(s, MemberSizingOptions(buckling_length=1e-6, stability=False))
    info = p["info"]
    E = s["edges"]
    inner = ~np.asarray(mesh["boundary_vertex"], bool)[E].all(axis=1)
    mis = QM.edge_misalignment(s["V"], E[inner], cross["V"], cross["F"], cross["d1"], cross.get("d2"))
    # how far planarization took the structure from its design surface (vertical distance at the same xy)
    z_design, _ = lift_to_surface(design["V"], design["F"], s["V"][:, :2])
    rise = float(np.ptp(design["V"][:, 2]))
    dz = float(np.abs(s["V"][:, 2] - z_design).max())
    strict = chk["planarity_max"] < 5e-3 and chk["planarity_mean"] < 1e-3 and chk["eq_res_rel"] < 1e-6
    valid = chk["planarity_max"] < 5e-3 and chk["planarity_mean"] < 1e-3 and chk["eq_res_rel"] < MAX_RESIDUAL_COUNTED
    light = sd["mass_per_m"] <= LIGHTEST + 1e-9       # members at the catalogue's lightest section
    chi = buckling_share(sd, r_sd["axial_force"])
    near = dz <= MAX_SURFACE_DEVIATION * rise
    row = {"mesh": label, "vertices": len(s["V"]), "members": len(s["edges"]),
           "faces": int(len(s["face_offsets"]) - 1), "non_quads": int(info["n_non_quads"]),
           "mean_edge_m": chk["length"] / len(s["edges"]),
           "w_planarize": w, "w_sized": w_sized,
           "plan_max": chk["planarity_max"], "plan_mean": chk["planarity_mean"], "eq_res": chk["eq_res_rel"],
           "plan_max_planarize": info["planarity_max"], "eq_res_planarize": info["equilibrium_residual_rel_max"],
           "input_plan_max": info["planarity_input_max"], "movement_max_m": info["max_movement_m"],
           "sum_fl": chk["sum_fl"], "total_load_kn": info["total_load_n"] / 1e3,
           "lp_tension": chk["load_path"]["tension_fl_n_m"], "lp_load": chk["load_path"]["load_term_n_m"],
           "lp_reaction": chk["load_path"]["reaction_term_n_m"],
           "lp_residual": chk["load_path"]["identity_residual_n_m"],
           "max_compression_kn": info["max_compression_n"] / 1e3, "max_tension_kn": info["max_tension_n"] / 1e3,
           "mass_stress": st["total_mass_kg"], "mass_disp": sd["total_mass_kg"],
           "mass_first_order": sd["mass_first_order_kg"], "alpha_cr": sd.get("alpha_cr_min", float("nan")),
           "max_util": float(np.max(sd["utilization"])), "design_ok": bool(sd["converged"]),
           "stress_ok": bool(st["converged"]),
           "mass_stress_nb": nb_st["total_mass_kg"], "mass_disp_nb": nb_sd["total_mass_kg"],
           "continuous_mass": sd["continuous_mass_kg"],
           "disp_rounds": sd["displacement_rounds"], "converged": bool(st["converged"] and sd["converged"]),
           "disp_stress_only_m": r_st["max_displacement"], "disp_limit_m": r_sd["displacement_limit"],
           "eaf_stress": r_st["axial_energy_fraction"], "eaf_disp": r_sd["axial_energy_fraction"],
           "misalignment_deg": float(np.median(mis)), "valid": bool(valid), "near": bool(near),
           "strict": bool(strict), "light_members": float(light.mean()),
           "light_mass_share": float(sd["mass"][light].sum() / sd["total_mass_kg"]),
           "dz_max_m": dz, "dz_rel": dz / rise, "n_corner_ears": int(mesh.get("n_corner_ears", 0) or 0),
           "buckling_mass_share": chi["share"], "chi_mass_mean": chi["chi_mean"],
           "time_s": time.perf_counter() - t0}
    return row


def buckling_share(sizing, N):
    """Of the members in compression under the frame analysis' axial forces N (N, tension positive): the share of
    the total mass in members whose buckling reduction chi (EN 1993-1-1 6.3.1.2, at the chosen section) is below
    0.5, and the mass-weighted mean chi over the compression members."""
    props = chs_properties(sizing["outer_diameter"], sizing["wall_thickness"])
    chi, _ = buckling_reduction(sizing["buckling_length"], props["i"], sizing["E"], sizing["f_y"],
                                sizing["imperfection_alpha"])
    mass = sizing["mass"]
    comp = np.asarray(N) < 0
    c = comp & (chi < 0.5)
    return {"share": float(mass[c].sum() / mass.sum()),
            "chi_mean": float((chi * mass)[comp].sum() / max(mass[comp].sum(), 1e-300))}


def stress_isotropy(field):
    """Of the design surface's principal membrane stresses (StressField sigma1, sigma2 per vertex): the
    planform-area-weighted median of r = sign(sigma1 sigma2) min(|sigma1|, |sigma2|) / max(|sigma1|, |sigma2|)
    (1: isotropic, the same stress in every direction; 0: uniaxial; < 0: tension across compression) and the
    area share with r > 0.7."""
    s1, s2 = np.asarray(field["sigma1"], float), np.asarray(field["sigma2"], float)
    a = vertex_areas(np.asarray(field["V"])[:, :2], np.asarray(field["F"], np.int64))
    big = np.maximum(np.abs(s1), np.abs(s2))
    r = np.sign(s1 * s2) * np.minimum(np.abs(s1), np.abs(s2)) / np.where(big > 0, big, 1.0)
    o = np.argsort(r)
    cw = np.cumsum(a[o]) / a.sum()
    return {"median": float(r[o][np.searchsorted(cw, 0.5)]), "share_07": float(a[r > 0.7].sum() / a.sum())}


def run_case(name, angles, out, failed, remesh=True, curvature=True):
    t0 = time.perf_counter()
    b, m = load_case(name)
    edge = EDGE.get(name, 1.5)
    field, met, _ = optimize_shell(m, b, ShellOptions(panel_load_n_per_m2=PANEL, area_load_n_per_m2=AREA,
                                                      area_load_reference="surface", include_member_weight=True,
                                                      max_iterations=SHELL_ITERATIONS.get(name, 150)))
    cr = cross_field(field["V"], field["F"], field["dir1"], field.get("sigma1"), field.get("sigma2"),
                     field.get("boundary_vertex"))
    meshA, _ = quad_extract(cr, b, QuadExtractOptions(edge_length=edge))
    t_a = time.perf_counter() - t0
    hA = planform_mean_height(field["V"], field["F"])
    # same supported heights as A's design surface (free_z supports are chosen by the optimizer)
    fair = fair_surface(m, mean_height=hA, support_z=field["V"][:, 2])
    dz = fair["V"][:, 2] - field["V"][:, 2]
    print(f"\n## {name}: {len(m['V'])}-vertex planform mesh, edge length {edge} m; shell optimization "
          f"{met['iterations']} it, max RMS {met['max_rms_residual']:.1e}, A mesh {t_a:.1f} s")
    print(f"   design surfaces: A apex {field['V'][:, 2].max():.3f} m, mean height {hA:.3f} m, thin-plate energy "
          f"{thin_plate_energy(field['V'], field['F']):.3f}; B (fair) apex {fair['apex_height']:.3f} m, mean "
          f"{fair['mean_height']:.3f} m, energy {fair['thin_plate_energy']:.3f}; "
          f"|zB - zA| max {np.abs(dz).max():.3f} m, "
          f"RMS {np.sqrt(np.mean(dz ** 2)):.3f} m")
    iso = stress_isotropy(field)
    print(f"   A's principal membrane stresses: area-weighted median of min/max (signed) {iso['median']:.2f}, area "
          f"share nearly isotropic (> 0.7) {100 * iso['share_07']:.0f} %")
    global CASE
    CASE = name
    rows = [evaluate("A (optimized)", meshA, b, field, cr)]
    rows[0]["shell_rms"] = float(met["max_rms_residual"])
    rows[0]["isotropy_median"], rows[0]["isotropy_share_07"] = iso["median"], iso["share_07"]
    rows[0]["valid"] = rows[0]["valid"] and met["max_rms_residual"] < 1e-2   # the optimization reached its sets
    variants = [(f"B grid {ang:g} deg", lambda ang=ang: grid_quad_mesh(fair, b, edge, angle_deg=ang)) for ang in angles]
    if remesh:
        variants.append(("B remeshed", lambda: remeshed_quad_mesh(fair, b, edge)))
    if curvature:
        variants.append(("B curvature lines", lambda: curvature_quad_mesh(fair, b, edge)[0]))
    for label, make in variants:
        try:
            rows.append(evaluate(label, make(), b, fair, cr))
        except (ValueError, RuntimeError) as e:   # e.g. MechanismError of the frame analysis
            print(f"   {label}: FAILED: {type(e).__name__}: {str(e)[:200]}")
            failed.append((name, label, f"{type(e).__name__}: {str(e)[:120]}"))
    for r in rows:
        r["case"] = name
        out.append(r)
    print_table(rows)
    return rows


def print_table(rows):
    hdr = ("| mesh | vertices | members | non-quads | planarity max / mean (%) | eq. residual rel. max | "
           "sum abs(f) l (MN m) | w planarize / sized (N/m) | mass stress (kg) | mass stress+disp (kg) | "
           "disp rounds | axial energy stress / +disp | misalign. (deg) | max dz / rise | meets targets | "
           "ratio stress | "
           "ratio stress+disp | time (s) |")
    print(hdr)
    print("|" + "|".join(["---"] * (hdr.count("|") - 1)) + "|")
    A = rows[0]
    for r in rows:
        ra = r["mass_stress"] / A["mass_stress"]
        rd = r["mass_disp"] / A["mass_disp"]
        print(f"| {r['mesh']} | {r['vertices']} | {r['members']} | {r['non_quads']} | "
              f"{100 * r['plan_max']:.2e} / {100 * r['plan_mean']:.1e} | {r['eq_res']:.1e} | {r['sum_fl'] / 1e6:.2f} | "
              f"{r['w_planarize']:.1f} / {r['w_sized']:.1f} | {r['mass_stress']:.0f} | {r['mass_disp']:.0f} | "
              f"{r['disp_rounds']} | {r['eaf_stress']:.4f} / {r['eaf_disp']:.4f} | {r['misalignment_deg']:.1f} | "
              f"{r['dz_rel']:.3f} | {'yes' if r['strict'] else 'NO'} | {ra:.2f} | {rd:.2f} | "
              f"{r['time_s']:.1f} |")
    print("   design (stress+disp): " + "; ".join(
        f"{r['mesh']}: first-order {r['mass_first_order']:.0f} kg, alpha_cr {r['alpha_cr']:.2f}, max util "
        f"{r['max_util']:.3f}, converged {'yes' if r['design_ok'] else 'NO'} (stress only: "
        f"{'yes' if r['stress_ok'] else 'NO'})" for r in rows), flush=True)
    print("   further: " + "; ".join(
        f"{r['mesh']}: mean member {r['mean_edge_m']:.2f} m, max compression {r['max_compression_kn']:.1f} kN, "
        f"tension {r['max_tension_kn']:.1f} kN, disp. stress-sized {r['disp_stress_only_m'] * 1e3:.0f} mm / limit "
        f"{r['disp_limit_m'] * 1e3:.0f} mm, input planarity max {100 * r['input_plan_max']:.1f} %, max movement "
        f"{r['movement_max_m']:.3f} m, planarize's own check: planarity max {100 * r['plan_max_planarize']:.2e} %, "
        f"residual {r['eq_res_planarize']:.1e}, members at the lightest section {100 * r['light_members']:.0f} % "
        f"({100 * r['light_mass_share']:.0f} % of the mass), buckling-governed (chi < 0.5) mass share "
        f"{100 * r['buckling_mass_share']:.0f} %, mass-weighted chi {r['chi_mass_mean']:.2f}, corner ears cut "
        f"{r['n_corner_ears']}, continuous mass {r['continuous_mass']:.0f} kg, converged {r['converged']}"
        for r in rows))
    # Maxwell's load-path theorem (nodes.planarize_check.load_path): sum |f| l = 2 sum_T f l + load term + thrust
    print("   load path (MN m): sum|f|l = 2 x tension + loads x height + reactions' thrust (identity residual): "
          + "; ".join(
        f"{r['mesh']}: {r['sum_fl'] / 1e6:.2f} = 2 x {r['lp_tension'] / 1e6:.2f} + {r['lp_load'] / 1e6:.2f} + "
        f"{r['lp_reaction'] / 1e6:.2f} ({r['lp_residual'] / 1e6:.0e})" for r in rows))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="shell_square,rect_fixed,shell_rect_two_edges,shell_freeform")
    ap.add_argument("--angles", default="0,30,45", help="grid angles of mesh B, deg")
    ap.add_argument("--no-remesh", action="store_true", help="skip the isotropic-remeshing variant of mesh B")
    ap.add_argument("--no-curvature", action="store_true", help="skip the curvature-line variant of mesh B")
    ap.add_argument("--dump", default=None, help="directory: save every planarize input as .npz")
    a = ap.parse_args(argv)
    global DUMP_DIR
    DUMP_DIR = a.dump
    t0 = time.perf_counter()
    out, failed = [], []
    for name in a.cases.split(","):
        run_case(name, [float(x) for x in a.angles.split(",")], out, failed, remesh=not a.no_remesh,
                 curvature=not a.no_curvature)
    def ratio(r, key):
        a = next(x for x in out if x["case"] == r["case"] and x["mesh"].startswith("A"))
        return r[key] / a[key], a

    print("\n## summary: mass(B)/mass(A) (paper 1.6, goal >= 1.5); sum abs(f) l ratio (paper: axial forces 2-3x)")
    counted = []
    for r in out:
        if not r["mesh"].startswith("B"):
            continue
        rd, a = ratio(r, "mass_disp")
        rs, _ = ratio(r, "mass_stress")
        rf, _ = ratio(r, "sum_fl")
        follows = r["misalignment_deg"] <= MISALIGNED_DEG
        use = (r["valid"] and a["valid"] and r["near"] and a["near"] and not follows
               and r["design_ok"] and a["design_ok"])
        why = "counted" if use else ("not counted: " + ", ".join(
            t for t, c in ((f"B misses planarity < 0.5 %/0.1 % or residual < {MAX_RESIDUAL_COUNTED:g}", not r["valid"]),
                           ("A misses the planarity/residual gate or its shell optimization max RMS >= 0.01",
                            not a["valid"]),
                           (f"planarization moved B off its surface by {r['dz_max_m']:.2f} m", not r["near"]),
                           (f"planarization moved A off its surface by {a['dz_max_m']:.2f} m", not a["near"]),
                           (f"B follows the stress field (median misalignment <= {MISALIGNED_DEG:g} deg)", follows),
                           (f"B's design did not converge (alpha_cr {r['alpha_cr']:.2f}, max util {r['max_util']:.2f})",
                            not r["design_ok"]),
                           (f"A's design did not converge (alpha_cr {a['alpha_cr']:.2f}, max util {a['max_util']:.2f})",
                            not a["design_ok"]))
            if c))
        rnb, _ = ratio(r, "mass_disp_nb")
        rfo, _ = ratio(r, "mass_first_order")
        rnbs, _ = ratio(r, "mass_stress_nb")
        print(f"   {r['case']:22s} {r['mesh']:17s} stress+disp {rd:5.2f}  first-order {rfo:5.2f}  stress {rs:5.2f}  "
              f"sum|f|l {rf:5.2f}  "
              f"no buckling: stress+disp {rnb:5.2f} stress {rnbs:5.2f}  ({why})")
        if use:
            counted.append(r)
    for case, label, err in failed:
        print(f"   {case:22s} {label:16s} not counted: failed ({err})")
    print("\n## where B's extra sum|f|l comes from (Maxwell's load-path theorem, nodes.planarize_check.load_path):\n"
          "   sum|f|l(B) - sum|f|l(A) = 2 (tension B - tension A) + (load term B - A) + (thrust term B - A), "
          "as fractions of sum|f|l(A)")
    for r in out:
        if not r["mesh"].startswith("B"):
            continue
        _, a = ratio(r, "sum_fl")
        S = a["sum_fl"]
        print(f"   {r['case']:22s} {r['mesh']:17s} {(r['sum_fl'] - S) / S:+6.2f} = "
              f"{2 * (r['lp_tension'] - a['lp_tension']) / S:+6.2f} (tension) "
              f"{(r['lp_load'] - a['lp_load']) / S:+6.2f} "
              f"(loads x height) {(r['lp_reaction'] - a['lp_reaction']) / S:+6.2f} (thrust)"
              f"{'' if r in counted else '   [not counted]'}")
    for grp, rows in (("all structures", out), ("the counted comparison (A and counted B)",
                                                [r for r in out if r["mesh"].startswith("A") or r in counted])):
        ok_pl = all(r["plan_max"] < 5e-3 and r["plan_mean"] < 1e-3 for r in rows)
        ok_eq = all(r["eq_res"] < 1e-6 for r in rows)
        print(f"{grp}: planarity max < 0.5 % and mean < 0.1 %: {ok_pl}; equilibrium residual < 1e-6 of the total "
              f"load at every free vertex: {ok_eq}")
    print(f"total time {time.perf_counter() - t0:.0f} s")

    def kind(r):
        return "remeshed" if "remeshed" in r["mesh"] else "curvature" if "curvature" in r["mesh"] else "grid"

    def stats(vals):
        v = np.asarray(vals, float)
        return (f"n {len(v)}, min {v.min():.2f}, median {np.median(v):.2f}, max {v.max():.2f}" if len(v) else "n 0")

    print("\n## distribution of mass(B)/mass(A) over the counted pairs (stress+disp | stress only | sum abs(f) l)")
    groups = [("all counted", counted)]
    groups += [(f"boundary {c}", [r for r in counted if r["case"] == c]) for c in dict.fromkeys(r["case"] for r in out)]
    groups += [(f"B kind {k}", [r for r in counted if kind(r) == k]) for k in ("grid", "remeshed", "curvature")]
    groups += [("every B pair, counted or not", [r for r in out if r["mesh"].startswith("B")])]
    for lab, rows in groups:
        print(f"   {lab:38s} stress+disp: {stats([ratio(r, 'mass_disp')[0] for r in rows])} | stress: "
              f"{stats([ratio(r, 'mass_stress')[0] for r in rows])} | "
              f"sum|f|l: {stats([ratio(r, 'sum_fl')[0] for r in rows])}"
              f" | no buckling, stress+disp: {stats([ratio(r, 'mass_disp_nb')[0] for r in rows])}"
              f" | no buckling, stress: {stats([ratio(r, 'mass_stress_nb')[0] for r in rows])}")
    for r in [x for x in out if x["mesh"].startswith("A")]:
        print(f"   {r['case']:22s} A: stress isotropy median {r['isotropy_median']:.2f} (share > 0.7: "
              f"{100 * r['isotropy_share_07']:.0f} %), "
              f"buckling-governed mass share {100 * r['buckling_mass_share']:.0f} %, "
              f"mass / continuous mass {r['mass_disp'] / r['continuous_mass']:.2f}")

    def rmin(rows, key="mass_disp"):
        v = [ratio(r, key)[0] for r in rows]
        return round(float(min(v)), 4) if v else None

    used = [r for r in out if r["mesh"].startswith("A") or r in counted]
    eaf = min(min(r["eaf_stress"], r["eaf_disp"]) for r in used)
    eaf_a = min(min(r["eaf_stress"], r["eaf_disp"]) for r in out if r["mesh"].startswith("A"))
    med = [ratio(r, "mass_disp")[0] for r in counted]
    print(json.dumps({"bench": "fig12", "min_mass_ratio": rmin(counted),
                      "min_axial_energy_fraction": round(float(eaf), 4),
                      "min_axial_energy_fraction_A": round(float(eaf_a), 4),
                      "median_mass_ratio": round(float(np.median(med)), 4) if med else None,
                      "min_mass_ratio_stress_only": rmin(counted, "mass_stress"),
                      "min_mass_ratio_first_order": rmin(counted, "mass_first_order"),
                      "min_mass_ratio_grid": rmin([r for r in counted if kind(r) == "grid"]),
                      "min_mass_ratio_remeshed": rmin([r for r in counted if kind(r) == "remeshed"]),
                      "min_mass_ratio_curvature": rmin([r for r in counted if kind(r) == "curvature"]),
                      "min_sum_fl_ratio": rmin(counted, "sum_fl"),
                      "min_mass_ratio_no_buckling": rmin(counted, "mass_disp_nb"),
                      "n_counted": len(counted),
                      "n_pairs": sum(r["mesh"].startswith("B") for r in out) + len(failed)}))


if __name__ == "__main__":
    main()
