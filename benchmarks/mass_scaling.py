"""What mass scaling (``Scene.mass_scaling``) changes in the model: per size and case the spread
of the cells' own bond frequencies against omega_max (why a few cells bound the step), and per
gain the cells made heavier, the mass added, the largest factor, the stability limit against
the faithful one, and the host time the scaling takes.

    PYTHONPATH=. python benchmarks/mass_scaling.py [--sizes 500 2000 5000] [--cases A B]
                                                   [--gains 1.5 2 3] [--alpha 60] [--seed 0]

(How far the results move: ``ensemble_accuracy.py`` with the variants "default mass scaling S".)
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import jaxcrush as jc
from jaxcrush.model.prepare import host_model
from jaxcrush.model.stability import cell_frequencies

from _machine import describe_machine


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 5000])
    ap.add_argument("--cases", nargs="+", default=["A", "B"], choices=["A", "B"])
    ap.add_argument("--gains", type=float, nargs="+", default=[1.5, 2.0, 3.0])
    ap.add_argument("--alpha", type=float, default=60.0, help="the three-contact scene's alpha (deg); 0: diametral")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    describe_machine()
    alpha = math.radians(args.alpha)

    def scene(case, gain):
        return (jc.Scene.three_contacts(alpha, case, mass_scaling=gain) if alpha
                else jc.Scene.diametral(case, mass_scaling=gain))

    grains = {n: jc.tessellate_cylinder(n, seed=args.seed) for n in args.sizes}
    print("| N | case | omega_max | cells' own frequencies: median / 90th / 99th percentile / largest |")
    print("|---|---|---|---|")
    for n, tess in grains.items():
        for case in args.cases:
            host, params, info = host_model(tess, scene(case, 1.0))
            own = cell_frequencies(host, params, scene(case, 1.0).bond_tangential, scene(case, 1.0).bond_forces == "energy")
            print(f"| {n} | {case} | {info['omega_max']:.1f} | "
                  + " / ".join(f"{x:.1f}" for x in np.percentile(own, [50, 90, 99, 100])) + " |", flush=True)
    print()
    print("| N | case | gain | cells scaled | mass added | largest factor | dt_limit / faithful | scaling s |")
    print("|---|---|---|---|---|---|---|---|")
    for n, tess in grains.items():
        for case in args.cases:
            for gain in args.gains:
                t0 = time.perf_counter()
                _, _, info = host_model(tess, scene(case, gain))
                seconds = time.perf_counter() - t0
                m = info["mass_scaling"]
                print(f"| {n} | {case} | {gain:g} | {m['cells']} ({100 * m['cells'] / n:.0f} %) | "
                      f"{100 * m['mass_added']:.1f} % | {m['largest_factor']:.1f} | "
                      f"{info['dt_limit'] / info['dt_limit_unscaled']:.3f} | {seconds:.0f} |", flush=True)


if __name__ == "__main__":
    main()
