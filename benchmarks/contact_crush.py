"""Claim 5 (Fmax converges with N) against the crushing under the walls: the diametral test
(case A) per N and seed, with the paper's uniform bond strength and with the bonds near the two
contact lines made stronger.

    PYTHONPATH=. python benchmarks/contact_crush.py --sizes 200 500 1000 2000 --seeds 0 1 2 --json LOG
    PYTHONPATH=. python benchmarks/contact_crush.py --tables-from LOG
    PYTHONPATH=. python benchmarks/contact_crush.py --study STUDY.npz [MORE.npz ...] --figure F.png

(``--study``: the same measures for the size sweeps of saved studies, merged, from their
summaries, and their Fmax(N), delta_crit(N) figure.)

A flat wall pressing a cylinder concentrates the load on a strip whose Hertz half-width
a = sqrt(4 f R / (pi E)) (f the force per unit thickness, E = k* the patch test's modulus) is
~0.06 d at the study's peak forces, about one cell at N = 2000: below that size the load
enters through a few cells whatever N is, and the stress under the contact, far above the
bond strength in shear, grows as the cells shrink. If Fmax falls with N because the grain
crushes under the walls first, a grain whose bonds within ``--radius`` of the contact lines
are ``--factor`` times stronger (the same zone, in units of d, at every N) should break in
the centre and its Fmax should not fall with N. Each (N, seed, variant) is one JSON line of
``--json`` (runs in the log are skipped), with the first peak (the study's rule), the bonds
broken by it and where, and the run's force curve.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxcrush as jc  # noqa: E402
from jaxcrush.study.report import _mech2 as draw_size_sweep  # noqa: E402
from jaxcrush.study.study import first_peak  # noqa: E402

from _log import append_row, done_keys, read_rows  # noqa: E402
from _machine import describe_machine  # noqa: E402

VARIANTS = ("uniform", "strong contacts")
THICKNESS = 0.5  # the cylinder's, d


def near_contacts(xy: np.ndarray, radius: float) -> np.ndarray:
    """``[n]`` bool: points ``xy [n, 2]`` of the cross-section within ``radius`` of the top
    (0, d/2) or bottom (0, -d/2) contact line."""
    return np.hypot(xy[:, 0], 0.5 - np.abs(xy[:, 1])) < radius


def hertz_over_cell(fmax: float, n_cells: int) -> float:
    """The Hertz half-width of a cylinder's line contact on a rigid flat at force ``fmax``
    (per unit thickness f = fmax / h, R = d/2, plane-strain modulus k*: nu = 0 for k_t = k_n),
    over the mean cell size (volume / N)^(1/3)."""
    volume = np.pi / 4 * THICKNESS
    return float(np.sqrt(4 * fmax / THICKNESS * 0.5 / np.pi) / (volume / n_cells) ** (1 / 3))


def member(n, seed, variant, radius, factor, cap):
    tess = jc.tessellate_cylinder(n, seed=seed)
    params = jc.Params.for_case("A")
    zone = near_contacts(tess.face_centroid[:, :2], radius)
    if variant == "strong contacts":
        strength = np.where(zone, factor * params.sigma_n, params.sigma_n)
        params = params.replace(sigma_n=strength, sigma_t=strength)
    res = jc.simulate(tess, jc.Scene.diametral("A"), params, max_displacement=cap, stop_after_peak=0.5,
                      progress=False)
    force = res.wall_normal_force[:, res.wall_names.index("top")]
    broken = res.broken_count.sum(axis=1)
    peak = first_peak(force, broken)
    at_peak = np.flatnonzero((res.bond_break_step >= 0) & (res.bond_break_step < (peak + 1) * res.record_every))
    xy = tess.face_centroid[at_peak, :2]
    return dict(fmax=float(force[peak]), delta_crit=float(res.top_displacement[peak]), broken_at_peak=len(at_peak),
                near_contacts_at_peak=int(zone[at_peak].sum()), zone_bonds=int(zone.sum()),
                tension_at_peak=int((res.bond_break_mode[at_peak] == 0).sum()),
                centre_at_peak=int((np.abs(xy[:, 1]) < 0.25).sum()), status=res.status, steps=res.steps,
                wall_s=res.wall_time, top_displacement=res.top_displacement.tolist(), force=force.tolist())


def tables(rows) -> str:
    lines = ["| N | variant | seeds | Fmax, mean +- std | Hertz half-width / cell size | delta_crit, mean | bonds broken "
             "by the peak, mean | of them near the contacts | in tension | in the centre (abs y < d/4) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for key in sorted({(r["cells"], r["variant"], r["radius"], r["factor"]) for r in rows}):
        rs = [r for r in rows if (r["cells"], r["variant"], r["radius"], r["factor"]) == key]
        f = np.array([r["fmax"] for r in rs])
        b = np.array([r["broken_at_peak"] for r in rs], float)
        share = [np.sum([r[k] for r in rs]) / max(b.sum(), 1) for k in ("near_contacts_at_peak", "tension_at_peak",
                                                                         "centre_at_peak")]
        name = key[1] if key[1] == "uniform" else f"{key[1]} (x{key[3]:g} within {key[2]:g} d)"
        lines.append(f"| {key[0]} | {name} | {len(rs)} | {f.mean():.4g} +- {f.std():.2g} | "
                     f"{hertz_over_cell(f.mean(), key[0]):.2f} | "
                     f"{np.mean([r['delta_crit'] for r in rs]):.3g} | {b.mean():.0f} | "
                     + " | ".join(f"{100 * s:.0f} %" for s in share) + " |")
    return "\n".join(lines + ["", "Machines: " + "; ".join(sorted({r["machine"] for r in rows}))])


def merged_size_sweep(paths) -> tuple[list, list[str]]:
    """The size-sweep runs of the studies saved at ``paths``, one per (N, replicate): a run
    that two studies both have is taken from the later path, and each such pair's relative
    difference in Fmax is reported (the same grain and scene: round-off apart, or the code's
    changes between the studies)."""
    chosen, notes = {}, []
    for path in paths:
        for r in jc.Study.load(path).size_sweep():
            key = (r.n_cells, r.replicate)
            if key in chosen:
                notes.append(f"N = {key[0]} replicate {key[1]}: Fmax {chosen[key].fmax:.5g} -> {r.fmax:.5g} "
                             f"({100 * (r.fmax / chosen[key].fmax - 1):+.2f} %)")
            chosen[key] = r
    return [chosen[k] for k in sorted(chosen)], notes


def study_table(paths, radius: float, figure: str | None) -> str:
    """The size sweep of the studies saved at ``paths`` (``merged_size_sweep``): per N, Fmax,
    the Hertz half-width over the cell size, and where the bonds broken by the first peak
    lie; ``figure``: a PNG of Fmax and delta_crit against N (the study's ``mech2.png``)."""
    runs, notes = merged_size_sweep(paths)
    lines = [f"Size sweep of {', '.join(paths)} (alpha = 0, case A; {len(runs)} runs)", "",
             "| N | runs | Fmax, mean +- std | Hertz half-width / cell size | delta_crit, mean +- std | bonds broken by "
             f"the peak, mean | of them within {radius:g} d of the contacts | in the centre (abs y < d/4) |",
             "|---|---|---|---|---|---|---|---|"]
    for n in sorted({r.n_cells for r in runs}):
        rs = [r for r in runs if r.n_cells == n]
        f, dc = np.array([r.fmax for r in rs]), np.array([r.delta_crit for r in rs])
        xy = np.concatenate([r.peak_broken_xy for r in rs])
        lines.append(f"| {n} | {len(rs)} | {f.mean():.4g} +- {f.std():.2g} | {hertz_over_cell(f.mean(), n):.2f} | "
                     f"{dc.mean():.3g} +- {dc.std():.2g} | {len(xy) / len(rs):.0f} | "
                     f"{100 * near_contacts(xy, radius).mean():.0f} % | {100 * (np.abs(xy[:, 1]) < 0.25).mean():.0f} % |")
    if notes:
        lines += ["", "Runs in more than one study: " + "; ".join(notes)]
    if figure:
        study = jc.Study.load(paths[-1])
        draw_size_sweep(study.replace_runs(runs), figure)
        lines += ["", f"figure: {figure}"]
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[200, 500, 1000, 2000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    ap.add_argument("--radius", type=float, default=0.1, help="the strengthened zone about each contact line (d)")
    ap.add_argument("--factor", type=float, default=10.0, help="its bonds' strength over the paper's")
    ap.add_argument("--cap", type=float, default=3e-3, help="displacement cap (d); a run also stops once the "
                    "force has fallen to half its peak")
    ap.add_argument("--json", help="the log, one JSON line per run (appended; runs in it are skipped)")
    ap.add_argument("--tables-from", nargs="+")
    ap.add_argument("--study", nargs="+", help="saved studies (study.npz): tabulate their size sweeps, merged, "
                    "instead of running")
    ap.add_argument("--figure", help="with --study: a PNG of Fmax and delta_crit against N")
    args = ap.parse_args()
    if args.study:
        print(study_table(args.study, args.radius, args.figure))
        return
    if args.tables_from:
        print(tables(read_rows(args.tables_from)))
        return
    if not args.json:
        raise SystemExit("--json LOG is needed to run (or --tables-from LOG to tabulate)")
    done = done_keys(args.json, lambda r: (r["cells"], r["seed"], r["variant"], r["radius"], r["factor"]))
    machine = describe_machine().lstrip("# ")
    for n in args.sizes:
        for seed in args.seeds:
            for variant in args.variants:
                if (n, seed, variant, args.radius, args.factor) in done:
                    continue
                row = dict(cells=n, seed=seed, variant=variant, radius=args.radius, factor=args.factor,
                           machine=machine, **member(n, seed, variant, args.radius, args.factor, args.cap))
                append_row(args.json, row)
                print(f"N={n} seed {seed} {variant}: Fmax {row['fmax']:.4g} at {row['delta_crit']:.3g} d, "
                      f"{row['broken_at_peak']} broken by the peak ({row['near_contacts_at_peak']} near the "
                      f"contacts), {row['steps']} steps, {row['wall_s']:.0f} s", flush=True)


if __name__ == "__main__":
    main()
