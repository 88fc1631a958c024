"""The domain record types that flow between nodes, with the contract of every field.

A record is a plain ``dict`` of numpy arrays and small JSON values (see :mod:`nodegraph.types`).
Units are SI. Index arrays are ``int64``, coordinates ``float64``. Extra fields are allowed
(a node may pass through what it received); the fields below are the guaranteed ones: the engine
fails a node whose output record lacks one, except fields documented as "optional".

Sign convention everywhere: tension positive, compression negative.
"""
from __future__ import annotations

from nodegraph.types import register_record

#: support kinds of BoundaryInput, the three colours of the paper's Fig. 10; stored as int8 codes
SUPPORT_KINDS = ("none", "free_z", "fixed")
SUPPORT_NONE, SUPPORT_FREE_Z, SUPPORT_FIXED = 0, 1, 2

BOUNDARY = register_record(
    "Boundary",
    "A planar boundary polygon with heights, support kinds and (2D problems) boundary forces.",
    {
        "polygon": "(n,2) float64, m: polygon vertices, counter-clockwise",
        "z": "(n,) float64, m: boundary height at each polygon vertex",
        "support": "(n,) int8: support kind of polygon edge i = (v_i, v_{i+1}); codes of SUPPORT_KINDS "
        "(0 none: unsupported, z free; 1 free_z: supported, z free; 2 fixed: supported, z fixed)",
        "forces": "(n,2) float64, N: force at each polygon vertex (zeros when has_forces is false)",
        "has_forces": "bool: forces were given (2D truss problem)",
        "reoriented": "bool: the input was clockwise and was reversed",
        "span": "float, m: diagonal of the polygon's bounding box",
    },
)

TRIMESH = register_record(
    "TriMesh",
    "A quality triangulation of the planar domain with boundary markers (paper section 4.1: x, y fixed).",
    {
        "V": "(nv,3) float64, m: vertices; z is an initial guess of the design surface "
        "(boundary heights on the boundary, harmonic extension inside)",
        "F": "(nf,3) int64: triangles, counter-clockwise in the xy-plane",
        "boundary_loop": "(nb,) int64: boundary vertices in counter-clockwise order, starting at polygon vertex 0",
        "boundary_vertex": "(nv,) bool",
        "vertex_edge": "(nv,) int64: polygon edge a boundary vertex lies on (-1 inside); a corner gets the edge it "
        "starts",
        "vertex_corner": "(nv,) int64: polygon vertex index of a corner vertex, -1 otherwise",
        "vertex_support": "(nv,) int8: support code of boundary vertices (a corner takes the stronger of its two "
        "edges), "
        "-1 inside",
        "edge_length": "float, m: target edge length used",
    },
)

AIRY_STRIP = register_record(
    "AiryStrip",
    "Piecewise-linear Airy potential just outside the domain (section 2.3 step 1, Fig. 5b): "
    "phi^j(x) = <grad_j, x> + gamma_j on the strip of polygon edge j.",
    {
        "polygon": "(n,2) float64, m",
        "grad": "(n,2) float64, N: gradient of phi^j on edge j = (v_j, v_{j+1}); grad_0 = 0",
        "gamma": "(n,) float64, N*m: offsets, gamma_0 = 0",
        "phi_vertex": "(n,) float64, N*m: phi at the polygon vertices",
        "equilibrium_residual": "[net fx, net fy, net moment] of the loads (N, N, N*m)",
    },
)

STRESS_FIELD = register_record(
    "StressField",
    "Design surface z = s(x, y) and Airy stress potential phi on the triangulated planform "
    "(FormStressOptimize; 2D mode has s = 0).",
    {
        "V": "(nv,3) float64, m: design surface vertices (x, y fixed; z = s)",
        "F": "(nf,3) int64",
        "phi": "(nv,) float64, N*m: Airy potential",
        "hessian_phi": "(nv,2,2) float64, N/m: Hessian of phi",
        "sigma1": "(nv,) float64, N/m: larger principal stress (tension positive)",
        "sigma2": "(nv,) float64, N/m: smaller principal stress",
        "dir1": "(nv,3) float64: unit 3D tangent vector of the sigma1 direction",
        "dir2": "(nv,3) float64: unit 3D tangent vector of the sigma2 direction",
        "boundary_vertex": "(nv,) bool",
        "vertex_support": "(nv,) int8 (see TriMesh)",
        "target": "float, N*m: the target functional, integral of |sigma1|+|sigma2| over the surface",
        "member_mass_kg": "float, kg: continuous estimate of the member mass rho_steel/f * target (shells)",
    },
)

CROSS_FIELD = register_record(
    "CrossField",
    "A smooth 4-fold direction field per face on the lifted surface (x, y, s).",
    {
        "V": "(nv,3) float64, m",
        "F": "(nf,3) int64",
        "d1": "(nf,3) float64: unit representative direction per face (d2 = n x d1)",
        "singular_vertices": "(k,) int64",
        "singular_index": "(k,) int64: signed index in quarter turns (+1: valence 3, -1: valence 5)",
    },
)

POLY_MESH = register_record(
    "PolyMesh",
    "A polygon mesh (mostly quads) with flat face storage.",
    {
        "V": "(nv,3) float64, m",
        "face_vertices": "(k,) int64: vertex indices of all faces, concatenated, counter-clockwise seen from +z",
        "face_offsets": "(nf+1,) int64: face f is face_vertices[face_offsets[f]:face_offsets[f+1]]",
        "boundary_vertex": "(nv,) bool",
        "vertex_support": "(nv,) int8 support code of boundary vertices, -1 inside",
        "planarity": "(nf,) float64: distance between the diagonals / mean edge length (quads; 0 for triangles)",
    },
)

STRUCTURE = register_record(
    "Structure",
    "A bar-and-joint structure: vertices, members, faces (panels), supports and member forces.",
    {
        "V": "(nv,3) float64, m",
        "edges": "(m,2) int64: members",
        "face_vertices": "(k,) int64 (see PolyMesh)",
        "face_offsets": "(nf+1,) int64",
        "supported": "(nv,) bool: vertex carries reactions (x, y, z for 'fixed' and 'free_z' kinds)",
        "vertex_support": "(nv,) int8",
        "axial_force": "(m,) float64, N: tension positive",
        "force_density": "(m,) float64, N/m: axial_force / length",
        "vertex_load": "(nv,3) float64, N: applied loads lumped to vertices (dead load, panels, area loads)",
        "residual": "(nv,) float64, N: norm of the equilibrium residual at each vertex (0 at supports)",
        "planarity": "(nf,) float64",
        "area_load_n_per_m2": "float, N/m^2: area load the forces were found for (panels + further area loads)",
        "panel_load_n_per_m2": "optional (Planarize in shell mode): float, N/m^2, the permanent part of "
        "area_load_n_per_m2 (panels, load case G); the rest is variable (Q)",
    },
)

SIZING = register_record(
    "Sizing",
    "Steel sections chosen per member.",
    {
        "section": "(m,) unicode array: section name per member, e.g. 'CHS 114.3x6.3'",
        "outer_diameter": "(m,) float64, m",
        "wall_thickness": "(m,) float64, m",
        "area": "(m,) float64, m^2",
        "second_moment": "(m,) float64, m^4",
        "utilization": "(m,) float64: design utilization (<= 1 is OK)",
        "mass": "(m,) float64, kg per member",
        "total_mass_kg": "float, kg",
        "continuous_mass_kg": "float, kg: sum |f| l rho / f_y, the quantity the optimization minimized",
        "grade": "str: steel grade",
        "E": "float, Pa",
        "G": "float, Pa",
        "density": "float, kg/m^3",
        "f_y": "float, Pa",
        "mass_first_order_kg": "optional (iterative mode): float, kg, mass after the first-order checks, before the "
        "stability design",
        "alpha_cr_min": "optional (iterative mode with stability): float, lowest alpha_cr of the ULS combinations",
    },
)

FEM_RESULT = register_record(
    "FEMResult",
    "Linear-elastic rigid-jointed frame analysis.",
    {
        "displacement": "(nv,3) float64, m",
        "rotation": "(nv,3) float64, rad",
        "end_forces": "(m,12) float64: local end forces/moments (N, N*m), node i then node j",
        "axial_force": "(m,) float64, N: tension positive",
        "utilization": "(m,) float64: axial plus bending",
        "axial_energy_fraction": "float: share of the elastic energy due to axial forces",
        "max_displacement": "float, m",
        "displacement_limit": "float, m",
        "combination_names": "list[str]: the load combinations checked (EN 1990 ULS and SLS by default)",
        "alpha_cr": "list[float]: lowest positive elastic critical load factor per ULS combination "
        "(in the order of the ULS names in combination_names; inf: no compression)",
        "governing_combination": "(m,) int64: index into combination_names of the ULS combination with the "
        "member's largest utilization",
        "axial_force_governing": "(m,) float64, N: tension positive, axial force of the governing combination "
        "(second-order where used)",
        "buckling_mode": "(nv,3) float64: translations of the vertices in the first buckling mode of the "
        "combination with the lowest alpha_cr, max norm 1",
        "buckling_alpha_cr": "float: that lowest alpha_cr",
        "cable_axial_force": "optional (only with bracing cables in the Sizing): (nc,k) float64, N, cable forces per "
        "combination, 0 where a cable went slack and was dropped",
        "cable_active": "optional (only with bracing cables): (nc,k) bool, the cables taut in each combination",
    },
)
