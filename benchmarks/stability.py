"""Stiff and extreme cases: each runs without NaN or Inf and with bounded energy, or is refused
before it starts with a clear message.

    python benchmarks/stability.py [--cells 2000] [--steps 400] [--big 20000] [--cases NAME ...]

One row per case: the chosen dt and its limit, steps run, status, the largest kinetic and
elastic energies against the work done by the walls, broken bonds, wall time. ``--big`` adds
the N = 20000 row (the stability limit and a few hundred steps). ``tests/test_stability.py``
runs the same cases at a small size.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import jaxcrush as jc

from _machine import describe_machine


def cases():
    """name -> (scene, params, simulate keyword arguments, seed keyword arguments). The
    reference uses plain uniform seeds, slivers included (minimum l0 ~ 1e-3 d at N = 5000)."""
    a = jc.Params.for_case("A")
    # The paper's explicit scheme throughout (case A's default is implicit dashpots, a row here).
    diametral = jc.Scene.diametral("A", bond_damping="explicit")
    return {
        "reference (case A)": (diametral, a, {}, {}),
        "case B": (jc.Scene.diametral("B"), jc.Params.for_case("B"), {}, {}),
        "k* x 1e4": (diametral, a.replace(k_n=a.k_n * 1e4, k_t=a.k_t * 1e4), {}, {}),
        "hard-core seeds (no slivers)": (diametral, a, {}, {"min_distance": "half spacing"}),
        "sigma_r x 1e6 (no breakage)": (diametral, a.replace(sigma_n=a.sigma_n * 1e6, sigma_t=a.sigma_t * 1e6), {}, {}),
        "sigma_r x 1e-6 (everything breaks)": (diametral, a.replace(sigma_n=a.sigma_n * 1e-6, sigma_t=a.sigma_t * 1e-6),
                                               {}, {}),
        "V x 100": (diametral, a.replace(velocity=a.velocity * 100), {}, {}),
        "damping ratio 0": (diametral, a.replace(damping=0.0), {}, {}),
        "damping ratio 5": (diametral, a.replace(damping=5.0), {}, {}),
        "alpha = pi/3": (jc.Scene.three_contacts(math.pi / 3, bond_damping="explicit"), a, {}, {}),
        "alpha = 80 deg": (jc.Scene.three_contacts(math.radians(80), bond_damping="explicit"), a, {}, {}),
        "float32": (diametral.replace(dtype="float32"), a, {}, {}),
        "implicit dashpots": (diametral.replace(bond_damping="implicit"), a, {}, {}),
        "dt 2x the limit (refused)": (diametral, a, {"dt_over_limit": 2.0}, {}),
    }


def run_case(n_cells, scene, params, kwargs, seed_kwargs, steps, seed=0):
    """Run one case for ``steps`` steps (at most); returns a dict of figures, or the refusal."""
    kwargs = dict(kwargs)
    over = kwargs.pop("dt_over_limit", None)
    domain = jc.Prism()
    if seed_kwargs.get("min_distance") == "half spacing":
        seed_kwargs = {"min_distance": 0.5 * (domain.volume / n_cells) ** (1 / 3)}
    seeds = jc.random_seeds(domain, n_cells, seed=seed, **seed_kwargs)
    tess = jc.tessellate(seeds, domain)
    if over is not None:
        from jaxcrush.model.prepare import prepare_host

        kwargs["dt"] = over * prepare_host(tess, scene, params)[2]["dt_limit"]
    try:
        res = jc.simulate(tess, scene, params, max_steps=steps, max_displacement=1.0, stop_after_peak=None,
                          records_per_chunk=5, record_interval=params.velocity * 1e-9, progress=False,
                          **kwargs)
    except ValueError as err:
        return dict(refused=str(err))
    energy = res.kinetic_energy + res.elastic_energy
    return dict(
        dt=res.dt, dt_limit=res.dt_limit, steps=res.steps, status=res.status,
        finite=bool(np.all(np.isfinite(energy)) and np.all(np.isfinite(res.displacement))),
        kinetic_max=float(np.nanmax(res.kinetic_energy)), elastic_max=float(np.nanmax(res.elastic_energy)),
        work=float(np.nanmax(np.abs(res.work))), broken=int(res.broken_count[-1].sum()),
        bonds=tess.n_faces, wall_s=res.wall_time, result=res,
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=2000)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--big", type=int, default=20000, help="cells of the large row (0: none)")
    ap.add_argument("--cases", nargs="+", default=None)
    args = ap.parse_args()
    print(describe_machine())
    print("| case | N | dt | dt limit | steps | status | max kinetic / work | max elastic / work | broken | run s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    table = cases()
    names = args.cases or list(table)
    jobs = [(name, args.cells) for name in names]
    if args.big:
        jobs.append(("reference (case A)", args.big))
    for name, n in jobs:
        t0 = time.perf_counter()
        row = run_case(n, *table[name], steps=args.steps)
        if "refused" in row:
            print(f"| {name} | {n} | | | | refused: {row['refused']} | | | | {time.perf_counter() - t0:.0f} |",
                  flush=True)
            continue
        w = max(row["work"], 1e-300)
        print(f"| {name} | {n} | {row['dt']:.3g} | {row['dt_limit']:.3g} | {row['steps']} | {row['status']} | "
              f"{row['kinetic_max'] / w:.3g} | {row['elastic_max'] / w:.3g} | {row['broken']} / {row['bonds']} | "
              f"{row['wall_s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
