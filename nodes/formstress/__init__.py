"""FormStressOptimize: Airy stress potential (and, for shells, design surface) of material-minimizing
structures. ``plane`` (2D trusses, section 2.3/4.2), ``convex`` (SOCP reference), ``shell`` (section 4.1)."""
