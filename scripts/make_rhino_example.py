"""Write graphs/shell_from_rhino.3dm, the boundary read by graphs/shell_from_rhino.json.

A 30 x 15 m rectangle in metres on layer "Boundary" (one closed polyline at z = 0), its two 15 m edges
x = 0 and x = 30 drawn as lines on the sub-layer "Boundary::fixed", the two 30 m edges on
"Boundary::none" (unsupported): the situation of graphs/shell_rect_two_edges.json, drawn as a Rhino user
would. Run from the repository root: ``python scripts/make_rhino_example.py``.
"""
from __future__ import annotations

from pathlib import Path

from nodes.rhino_io import read_3dm_boundary, write_3dm_boundary

POLYGON = [[0.0, 0.0], [30.0, 0.0], [30.0, 15.0], [0.0, 15.0]]
SUPPORT = ["none", "fixed", "none", "fixed"]  # edge i = (v_i, v_i+1)


def main() -> None:
    out = Path(__file__).resolve().parent.parent / "graphs" / "shell_from_rhino.3dm"
    write_3dm_boundary(out, POLYGON, z=0.0, support=SUPPORT, edge_layers=True)
    back = read_3dm_boundary(out)
    assert back["polygon"] == POLYGON and back["support"] == SUPPORT, back
    print(f"wrote {out.name} ({out.stat().st_size} bytes): {back}")


if __name__ == "__main__":
    main()
