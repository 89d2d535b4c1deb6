"""How nearly a study's diametral runs are split at their end: the smallest total area of intact
bonds whose breaking would separate the cells left of x = -P from those right of x = +P
(a minimum cut of the intact-bond graph, capacities the faces' areas, ``scipy``'s maximum flow),
beside the fragment rule's verdict (two fragments above 10 % of the mass).

    PYTHONPATH=. python benchmarks/ligaments.py STUDY.npz [--pole 0.3]

A run the fragment rule calls "intact" although its force has fallen to 5 % of the peak may be
two halves joined by a ligament of a few intact bonds (a hinge that carries no load): its cut
is then a small fraction of the diametral section d x h. Only the diametral scenes (alpha = 0,
the size sweep) are measured: their halves lie left and right of x = 0.
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import maximum_flow

import jaxcrush as jc

_SCALE = 1e6  # maximum_flow takes integer capacities: face areas in units of 1e-6 d^2


def ligament_area(tess, intact: np.ndarray, pole: float) -> float:
    """The smallest area of ``intact [n_bonds]`` faces separating the cells with centroid
    x < -pole from those with x > pole (d^2)."""
    a, b = tess.face_cells[intact].T
    cap = np.maximum(np.round(tess.face_area[intact] * _SCALE), 1).astype(np.int64)
    x = tess.centroid[:, 0]
    left, right = np.flatnonzero(x < -pole), np.flatnonzero(x > pole)
    n = tess.n_cells
    source, sink, big = n, n + 1, int(cap.sum()) + 1
    rows = np.concatenate([a, b, np.full(len(left), source), right])
    cols = np.concatenate([b, a, left, np.full(len(right), sink)])
    caps = np.concatenate([cap, cap, np.full(len(left) + len(right), big)])
    if caps.max() >= 2**31:
        raise ValueError("capacities overflow int32: lower _SCALE")
    graph = sp.csr_matrix((caps.astype(np.int32), (rows, cols)), shape=(n + 2, n + 2))
    graph.sum_duplicates()
    return maximum_flow(graph, source, sink).flow_value / _SCALE


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study")
    ap.add_argument("--pole", type=float, default=0.3, help="the cells beyond |x| > pole (d) are the two sides")
    args = ap.parse_args()
    study = jc.Study.load(args.study)
    print("| kind | N | replicate | pattern | how it ended | top at the end (d) | broken bonds | "
          "intact area joining the halves / (d h) |\n|---|---|---|---|---|---|---|---|")
    for r in study.runs:
        if r.kind == "four" or r.alpha != 0 or r.break_record is None:
            continue
        tess = jc.tessellate_cylinder(r.n_cells, seed=r.replicate)
        broken = r.break_record >= 0
        section = tess.domain.diameter * tess.domain.thickness
        cut = ligament_area(tess, ~broken, args.pole)
        print(f"| {r.kind} | {r.n_cells} | {r.replicate} | {r.pattern} | {r.status} | {r.top_displacement[-1]:.3g} | "
              f"{int(broken.sum())} | {100 * cut / section:.1f} % |")


if __name__ == "__main__":
    main()
