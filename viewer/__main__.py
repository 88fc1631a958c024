"""Render the synthetic sample records: ``python -m viewer KIND [--screenshot PNG] [--html HTML]``.

KIND is one of structure, fem, buckling, stress, cross, poly, boundary (buckling: a FEMResult with
made-up load-combination and buckling-mode fields). Without --screenshot/--html an
interactive window opens (needs a display). Useful to check the GL setup and the presets without
running a graph; ``nodegraph view GRAPH`` shows real node outputs.
"""
from __future__ import annotations

import argparse
import sys

from . import NoDisplayError, gl_probe, samples, show


def _sample(kind: str):
    s = samples.sample_structure(8)
    z = samples.sample_sizing(s)
    return {
        "structure": ({"Structure": s, "Sizing": z}, "bundle"),
        "fem": ({"Structure": s, "Sizing": z, "FEMResult": samples.sample_fem(s)}, "bundle"),
        "buckling": ({"Structure": s, "Sizing": z, "FEMResult": samples.sample_fem(s, stability=True)}, "bundle"),
        "stress": (samples.sample_stress_field(16), "StressField"),
        "cross": (samples.sample_cross_field(12), "CrossField"),
        "poly": (samples.sample_poly_mesh(8), "PolyMesh"),
        "boundary": (samples.sample_boundary(), "Boundary"),
    }[kind]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m viewer", description=__doc__.splitlines()[0])
    ap.add_argument("kind", nargs="?", default="fem", choices=["structure", "fem", "buckling", "stress", "cross",
                                                                 "poly", "boundary", "probe"])
    ap.add_argument("--screenshot", metavar="FILE.png")
    ap.add_argument("--html", metavar="FILE.html")
    ap.add_argument("--window-size", nargs=2, type=int, default=(1600, 1000), metavar=("W", "H"))
    ap.add_argument("--buckling", choices=["auto", "only", "off"], default="auto",
                    help="the FEM's buckling-mode subplot: auto (when the FEMResult has a mode), only, off")
    ap.add_argument("--buckling-scale", type=float, default=None, metavar="FRACTION",
                    help="amplitude of the buckling mode as a fraction of the span (default 0.05)")
    args = ap.parse_args(argv)
    if args.kind == "probe":
        ok, msg = gl_probe()
        print(("OK: " if ok else "FAILED: ") + msg)
        return 0 if ok else 1
    value, type_name = _sample(args.kind)
    try:
        paths = show(value, type_name, title=f"sample: {args.kind}", screenshot=args.screenshot, html=args.html,
                     window_size=tuple(args.window_size), buckling=args.buckling, buckling_scale=args.buckling_scale)
    except NoDisplayError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for p in paths:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
