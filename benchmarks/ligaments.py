"""The crack rules against alternatives, on a study's runs at their end.

    PYTHONPATH=. python benchmarks/ligaments.py STUDY.npz [--pole 0.3]

First table, the diametral runs: how nearly each is split, the smallest total area of intact
bonds whose breaking would separate the cells left of x = -P from those right of x = +P
(a minimum cut of the intact-bond graph, capacities the faces' areas, ``scipy``'s maximum flow),
beside the strict fragments (two above 10 % of the mass) and the parts (``jc.parts``); the
damage zone (twice the 90 % area quantile of the broken faces' distance) about the main
crack's mean line (the rule, ``analysis.damage_zone_width``) and, as it was measured before,
to the nearest main-crack face in the section, and to the nearest one in 3D. Second table,
every run: the pattern from all broken faces (the rule) and from the main crack's faces alone.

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
from scipy.spatial import cKDTree

import jaxcrush as jc
from jaxcrush.grain.fragments import _section
from jaxcrush.study.analysis import _main_crack, classify_pattern, damage_zone_width, parts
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


def nearest_width(tess, broken, crack, dims, quantile=0.9):
    """Twice the area quantile of the broken faces' distance to the nearest crack face, using
    the first ``dims`` coordinates (2: in the section, 3: in space)."""
    d, _ = cKDTree(tess.face_centroid[crack][:, :dims]).query(tess.face_centroid[broken][:, :dims])
    w = tess.face_area[broken]
    order = np.argsort(d)
    return float(2 * d[order][np.searchsorted(np.cumsum(w[order]) / w.sum(), quantile)])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study")
    ap.add_argument("--pole", type=float, default=0.3, help="the cells beyond |x| > pole (d) are the two sides")
    args = ap.parse_args()
    study = jc.Study.load(args.study)
    runs = [r for r in study.runs if r.break_record is not None]
    grains = {}
    for r in runs:
        if (r.n_cells, r.replicate) not in grains:
            grains[r.n_cells, r.replicate] = jc.tessellate_cylinder(r.n_cells, seed=r.replicate)
    print("| kind | N | replicate | how it ended | top at the end (d) | broken bonds | intact area joining the "
          "halves / (d h) | fragments > 10 % | parts > 10 % | crack faces / broken (area) | damage zone: about the "
          "mean line (rule) | to the nearest crack face, section | 3D |\n" + "|---" * 13 + "|")
    for r in runs:
        if r.kind == "four" or r.alpha != 0:
            continue
        tess = grains[r.n_cells, r.replicate]
        broken = r.break_record >= 0
        cut = ligament_area(tess, ~broken, args.pole)
        split = parts(tess, ~broken)
        row = (f"| {r.kind} | {r.n_cells} | {r.replicate} | {r.status} | {r.top_displacement[-1]:.3g} | "
               f"{int(broken.sum())} | {100 * cut / _section(tess):.1f} % | {jc.fragments(tess, ~broken).main()} | "
               f"{split.main()} |")
        if split.main() >= 2:
            crack = _main_crack(tess, split, broken)
            row += (f" {tess.face_area[crack].sum() / tess.face_area[broken].sum():.2f} | "
                    f"{damage_zone_width(tess, broken):.3f} | {nearest_width(tess, broken, crack, 2):.3f} | "
                    f"{nearest_width(tess, broken, crack, 3):.3f} |")
        else:
            row += " - | - | - | - |"
        print(row)
    print("\n| kind | case | alpha deg | shift | N | replicate | pattern (rule) | from the crack faces alone |\n"
          "|---|---|---|---|---|---|---|---|")
    for r in runs:
        tess = grains[r.n_cells, r.replicate]
        broken = r.break_record >= 0
        split = parts(tess, ~broken)
        alpha = None if (r.kind != "four" and r.alpha == 0) else r.alpha
        alone = classify_pattern(tess, _main_crack(tess, split, broken), alpha) if split.main() >= 2 else "intact"
        print(f"| {r.kind} | {r.case} | {np.degrees(r.alpha):.0f} | {r.shift:g} | {r.n_cells} | {r.replicate} | "
              f"{classify_pattern(tess, broken, alpha)} | {alone} |")


if __name__ == "__main__":
    main()
