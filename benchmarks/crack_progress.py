"""How far the crack has gone at multiples of delta_crit: the runs of a saved study, pictured and
tabulated (claim 3: "percolation needs about twice the peak displacement").

    python benchmarks/crack_progress.py --study docs/reproduction/N2000/study.npz \
        --min-alpha 50 --multiples 1 1.5 2 3 --picture progress.png

For every alpha run of case A (``--min-alpha`` and up, in deg) of the study: the percolation
(the crack rules' first record with two parts above 10 % of the mass) in units of the run's
delta_crit, the loading force at 2 delta_crit over Fmax, and the pattern; with ``--picture``,
one row per run of the cross-section at each multiple of delta_crit (the study pictures'
panels: broken faces coloured by the top displacement at break, cells filled by part).
"""

from __future__ import annotations

import argparse
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxcrush as jc  # noqa: E402
from jaxcrush.study import pictures  # noqa: E402


def record_at(run, multiple: float) -> int:
    """The first record at or past ``multiple`` x delta_crit (the last one if the run ended before)."""
    return min(int(np.searchsorted(run.top_displacement, multiple * run.delta_crit)), len(run.top_displacement) - 1)


def rows(runs) -> str:
    lines = ["| alpha | replicate | percolation / delta_crit | F(2 delta_crit) / Fmax | pattern at the end | end / delta_crit |",
             "|---|---|---|---|---|---|"]
    for r in runs:
        force = r.wall_normal_force[:, r.wall_names.index("top")]
        lines.append(f"| {math.degrees(r.alpha):.0f} | {r.replicate} | {r.percolation / r.delta_crit:.2f} | "
                     f"{force[record_at(r, 2.0)] / r.fmax:.2f} | {r.pattern} | "
                     f"{r.top_displacement[-1] / r.delta_crit:.1f} |")
    return "\n".join(lines)


def draw(runs, multiples, path) -> None:
    fig, axes = plt.subplots(len(runs), len(multiples), figsize=(3 * len(multiples), 3 * len(runs)), squeeze=False,
                             layout="constrained")
    for row, r in zip(axes, runs):
        tess, outlines = pictures._grain(r.n_cells, r.replicate)
        top = r.wall_names.index("top")
        for ax, m in zip(row, multiples):
            k = record_at(r, m)
            pictures._panel(ax, tess, outlines, r, k, r.top_displacement,
                            f"{math.degrees(r.alpha):.0f} deg rep {r.replicate}: {m:g} delta_crit "
                            f"({r.top_displacement[k]:.2g} d)\nF / Fmax {r.wall_normal_force[k, top] / r.fmax:.2f}")
    fig.suptitle(f"case A, N = {runs[0].n_cells}: the cross-section at multiples of delta_crit", fontsize=10)
    fig.savefig(path, dpi=60)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", required=True, help="a study file (study.npz or study.partial.npz)")
    ap.add_argument("--min-alpha", type=float, default=0.0, help="deg: the alpha runs at and above it")
    ap.add_argument("--multiples", type=float, nargs="+", default=[1.0, 1.5, 2.0, 3.0])
    ap.add_argument("--picture", default=None, help="write the cross-sections to this PNG")
    args = ap.parse_args()
    runs = sorted((r for r in jc.Study.load(args.study).runs
                   if r.kind == "alpha" and r.case == "A" and math.degrees(r.alpha) >= args.min_alpha - 1e-9),
                  key=lambda r: (r.alpha, r.replicate))
    if not runs:
        raise SystemExit(f"{args.study}: no case-A alpha runs at alpha >= {args.min_alpha} deg")
    print(f"{args.study}: N = {runs[0].n_cells}, {len(runs)} runs")
    print(rows(runs))
    if args.picture:
        draw(runs, args.multiples, args.picture)


if __name__ == "__main__":
    main()
