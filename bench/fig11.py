"""Fig. 11 of Kilian et al. 2017: optimizing with and without the alignment constraint (Equ. (9)) gives almost
the same design surface ("the difference in these meshes is mainly the combinatorics, not the geometric shape").
Prints max |dz| / span per example and the stress/curvature misalignment without the constraint (Fig. 11d).

Run from the repository root:  .venv/bin/python bench/fig11.py
"""
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from nodes.formstress.shell_examples import EXAMPLES, run_example

#: both runs are held near the same reference surface (the mesh's initial form), as in the paper's examples
#: ("proximity to a reference surface", section 4.1); with the default 1e-4 the unaligned run drifts to a taller,
#: lower-target form (docs/shell.md, "Fig. 11")
REFERENCE_WEIGHT = 1.0


def main(nv=1100):
    print(f"{'example':24s}{'align':>7s}{'iters':>7s}{'time s':>8s}{'max rms':>10s}{'target MNm':>12s}"
          f"{'misalign mean/p95 deg':>24s}{'max|dz| m':>11s}{'span m':>8s}{'max|dz|/span':>14s}")
    worst = 0.0
    for name in EXAMPLES:
        out = {}
        for align in (False, True):
            field, met, _, _ = run_example(name, nv, align_curvature=align, reference_weight=REFERENCE_WEIGHT)
            out[align] = (field, met)
        span = float(np.hypot(*np.ptp(out[True][0]["V"][:, :2], axis=0)))
        dz = float(np.abs(out[True][0]["V"][:, 2] - out[False][0]["V"][:, 2]).max())
        worst = max(worst, dz / span)
        for align in (False, True):
            _, m = out[align]
            print(f"{name:24s}{align!s:>7s}{m['iterations']:>7d}{m['time_s']:>8.2f}{m['max_rms_residual']:>10.1e}"
                  f"{m['target_n_m'] / 1e6:>12.3f}"
                  f"{m['alignment_mean_deg']:>12.2f}/{m['alignment_p95_deg']:<11.2f}"
                  + (f"{dz:>11.3f}{span:>8.1f}{dz / span:>14.4f}" if align else ""))
    print(f"load average: {os.getloadavg()}")
    print(json.dumps({"bench": "fig11", "max_dz_over_span": round(worst, 5)}))


if __name__ == "__main__":
    main()
