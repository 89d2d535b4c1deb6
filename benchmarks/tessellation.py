"""Tessellation speed: jaxcrush against voro++ (command line) on the same seeds in the prism.

    python benchmarks/tessellation.py [--sizes 500 5000 50000] [--repeats 3]

Prints one row per size: median wall times of jaxcrush's `tessellate` and of the voro++
process (290 plane walls, custom output), their ratio, and a check that both agree.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

import jaxcrush as jc

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from voro import have_voro, run_voro  # noqa: E402  (the tests' voro++ oracle)

from _machine import describe_machine


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[500, 5000, 50000])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(describe_machine())
    dom = jc.Prism()
    print(f"{'N':>7} {'jaxcrush s':>11} {'voro++ s':>9} {'ratio':>6} {'max vol rel diff':>17}")
    for n in args.sizes:
        seeds = jc.random_seeds(dom, n, seed=0)
        times, vtimes = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            tess = jc.tessellate(seeds, dom)
            times.append(time.perf_counter() - t0)
            if have_voro():
                ref = run_voro(seeds, dom)
                vtimes.append(ref.seconds)
        t = float(np.median(times))
        if vtimes:
            v = float(np.median(vtimes))
            diff = float(np.max(np.abs(ref.volume / tess.volume - 1)))
            print(f"{n:>7} {t:>11.3f} {v:>9.3f} {t / v:>6.2f} {diff:>17.2e}")
        else:
            print(f"{n:>7} {t:>11.3f} {'-':>9} {'-':>6} {'-':>17}")


if __name__ == "__main__":
    main()
