"""Time steps forced above the stability limit: what goes wrong, and what the energy watch sees.

    python benchmarks/forced_dt.py [--cells 100] [--factors 0.9 1.5 3 10] [--max-displacement 4e-3]

For case A and B, explicit and implicit dashpots, the diametral test at ``factor x dt_limit``
(``force_dt=True``), run with the watch off (``dynamics.scan.ENERGY_GROWTH`` patched to
infinity, so that every run goes to its normal end): Fmax and delta_crit, the status, the
largest ratio over the records of the kinetic energy to the walls' work (what the watch tests),
and the largest energy created, (kinetic + elastic + dissipated - work) / work.
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import jaxcrush as jc
from jaxcrush.run import simulate as _simulate

from _machine import describe_machine


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--factors", type=float, nargs="+", default=[0.9, 1.5, 3.0, 10.0])
    ap.add_argument("--max-displacement", type=float, default=4e-3)
    args = ap.parse_args()
    print(describe_machine(), flush=True)
    _simulate.ENERGY_GROWTH = np.inf  # the watch off: every run to its normal end
    warnings.simplefilter("ignore")
    tess = jc.tessellate_cylinder(args.cells, seed=args.seed)
    print("| case | dashpots | dt / dt_limit | Fmax | delta_crit | status | steps | max KE / work | max created / work |")
    print("|---|---|---|---|---|---|---|---|---|")
    for case in ("A", "B"):
        for damping in ("implicit", "explicit"):
            scene = jc.Scene.diametral(case, bond_damping=damping)
            limit = jc.simulate(tess, scene, max_steps=1, progress=False).dt_limit
            for f in args.factors:
                r = jc.simulate(tess, scene, dt=f * limit, force_dt=True, progress=False,
                                max_displacement=args.max_displacement)
                work = np.maximum(np.abs(r.work), 1e-300)
                created = (r.kinetic_energy + r.elastic_energy + r.dissipated_energy - r.work) / work
                print(f"| {case} | {damping} | {f:g} | {r.fmax:.4e} | {r.delta_crit:.3e} | {r.status} | {r.steps} | "
                      f"{np.max(r.kinetic_energy / work):.3g} | {np.max(created):.3g} |", flush=True)


if __name__ == "__main__":
    main()
