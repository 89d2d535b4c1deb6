"""Analysis of runs and the paper's study: percolation, crack surface, damage zone, pattern; the
study, its claims and report; TOML configurations and sweeps."""
