"""Baselines of the thesis's comparisons (ALVINN-style MLP, ROBIN-style RBF network, ELVIS)."""
