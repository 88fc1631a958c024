"""Independent oracles: ground-structure layout optimization (Dorn-Gomory-Greenberg, member adding)."""
