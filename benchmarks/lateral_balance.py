"""Claim 9 against the grain's size: how unequal the two lateral contact forces of the
three-contact test are before the first bond breaks, per N and replicate seed.

    PYTHONPATH=. python benchmarks/lateral_balance.py --sizes 200 500 1000 2000 --seeds 0 1 2 3 \
        --alphas 30 60 --json LOG
    PYTHONPATH=. python benchmarks/lateral_balance.py --tables-from LOG

The paper (N = 5000) reports that the two lateral contacts "experience the same force until
the first crack appears"; the study's rule asks for less than 5 % (``claims.lateral_imbalance``,
the measure used here). The model has no handedness (``tests/test_scenes.py``: a mirrored grain
mirrors the forces), so an imbalance is the grain's heterogeneity, which should shrink as the
cells under each contact get smaller. Each run is the study's scene and run control (case A by
default) run to ``--cap`` (past the first break at every N tried); each (N, seed, alpha) is one JSON
line of ``--json``, so that parts run in separate processes and members already in the log are
skipped. The log keeps each run's lateral forces against the top displacement.
"""

from __future__ import annotations

import argparse
import math

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxcrush as jc  # noqa: E402
from jaxcrush.study.claims import lateral_imbalance  # noqa: E402

from _log import append_row, done_keys, read_rows  # noqa: E402
from _machine import describe_machine  # noqa: E402

_MU_WALLS = jc.Params().mu_walls  # both cases' wall friction (the paper's mu_pw)


def member(n, seed, alpha_deg, case, cap, mu_walls):
    tess = jc.tessellate_cylinder(n, seed=seed)
    params = jc.Params.for_case(case, **({} if mu_walls is None else {"mu_walls": mu_walls}))
    res = jc.simulate(tess, jc.Scene.three_contacts(math.radians(alpha_deg), case), params, max_displacement=cap,
                      stop_after_peak=None, progress=False)
    broken = res.broken_count.sum(axis=1)
    # A run with no break by the cap is judged over its whole length past 0.3 of the cap.
    first_break = float(res.top_displacement[np.argmax(broken > 0)]) if broken.any() else float("nan")
    before, _ = lateral_imbalance(res.wall_names, res.wall_normal_force, broken, res.top_displacement,
                                  first_break if broken.any() else cap, float("inf"))
    f = res.wall_normal_force
    right, left = f[:, res.wall_names.index("right")], f[:, res.wall_names.index("left")]
    last = int(np.argmax(broken > 0)) - 1 if broken.any() else len(broken) - 1  # the last record before it
    return dict(first_break=first_break, imbalance=before,
                imbalance_last=float(abs(right[last] - left[last]) / (0.5 * (right[last] + left[last]))),
                steps=res.steps, wall_s=res.wall_time, top_displacement=res.top_displacement.tolist(),
                right=right.tolist(), left=left.tolist(), broken=broken.tolist())


def tables(rows) -> str:
    lines = ["| N | alpha deg | case | wall friction | seeds | imbalance before the first break (claim 9's measure): mean | largest "
             "| runs below 5 % | at the last record before it: mean | largest | first break, mean (d) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in sorted({(r["cells"], r["alpha"], r["case"], r.get("mu_walls", _MU_WALLS)) for r in rows}):
        rs = [r for r in rows if (r["cells"], r["alpha"], r["case"], r.get("mu_walls", _MU_WALLS)) == key
              and np.isfinite(r["imbalance"])]
        x = np.array([r["imbalance"] for r in rs])
        last = np.array([r["imbalance_last"] for r in rs])
        lines.append(f"| {key[0]} | {key[1]:g} | {key[2]} | {key[3]:g} | {len(rs)} | {100 * x.mean():.1f} % | {100 * x.max():.1f} % | "
                     f"{int((x < 0.05).sum())} of {len(x)} | {100 * last.mean():.1f} % | {100 * last.max():.1f} % | "
                     f"{np.nanmean([r['first_break'] for r in rs]):.3g}"
                     + "".join(f" ({n} without a break by the cap)" for n in [sum(np.isnan(r['first_break']) for r in rs)] if n)
                     + " |")
    return "\n".join(lines + ["", "Machines: " + "; ".join(sorted({r["machine"] for r in rows}))])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[200, 500, 1000, 2000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--alphas", type=float, nargs="+", default=[30.0, 60.0], help="degrees")
    ap.add_argument("--case", choices=["A", "B"], default="A")
    ap.add_argument("--mu-walls", type=float, default=None,
                    help="the walls' friction coefficient (default: the case's, Params.for_case)")
    ap.add_argument("--cap", type=float, default=8e-4, help="displacement cap (d): past the first break")
    ap.add_argument("--json", help="the log, one JSON line per run (appended; runs in it are skipped)")
    ap.add_argument("--tables-from", nargs="+")
    args = ap.parse_args()
    if args.tables_from:
        print(tables(read_rows(args.tables_from)))
        return
    if not args.json:
        raise SystemExit("--json LOG is needed to run (or --tables-from LOG to tabulate)")
    mu = _MU_WALLS if args.mu_walls is None else args.mu_walls
    done = done_keys(args.json, lambda r: (r["cells"], r["seed"], r["alpha"], r["case"], r.get("mu_walls", _MU_WALLS)))
    machine = describe_machine().lstrip("# ")
    for n in args.sizes:
        for seed in args.seeds:
            for alpha in args.alphas:
                if (n, seed, alpha, args.case, mu) in done:
                    continue
                row = dict(cells=n, seed=seed, alpha=alpha, case=args.case, mu_walls=mu, machine=machine,
                           **member(n, seed, alpha, args.case, args.cap, args.mu_walls))
                append_row(args.json, row)
                print(f"N={n} seed {seed} alpha {alpha:g}: imbalance {100 * row['imbalance']:.1f} % before the "
                      f"first break at {row['first_break']:.3g} d ({row['steps']} steps, {row['wall_s']:.0f} s)",
                      flush=True)


if __name__ == "__main__":
    main()
