"""The ``jaxcrush`` command line."""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

from ._analysis import classify_pattern, crack_surface, damage_zone_width, fragments, percolation
from ._export import cells_mesh, write_vtu
from ._plot import plot_force_displacement
from ._scene import Scene
from ._simulate import simulate
from ._tessellation import tessellate_cylinder

DEFAULT_CELLS = 300


def _cmd_run(args) -> int:
    scene = Scene.diametral(args.case, dtype=args.dtype)
    out = pathlib.Path(args.out)
    t0 = time.perf_counter()
    tess = tessellate_cylinder(args.cells, seed=args.seed)
    print(f"tessellated the grain (prism d=1, t=0.5, 290 sides, N={tess.n_cells}, "
          f"{tess.n_faces} bonds) in {time.perf_counter() - t0:.2f} s")
    res = simulate(tess, scene, max_displacement=args.max_displacement, progress=not args.quiet)
    out.mkdir(parents=True, exist_ok=True)
    print(f"diametral test, case {args.case}: {res.status} after {res.steps} steps "
          f"(dt = {res.dt:.3g}, {res.wall_time:.1f} s + {res.compile_time:.1f} s compile)")
    print(f"  Fmax = {res.fmax:.5g} k* d^2 at delta_crit = {res.delta_crit:.4g} d; "
          f"{int(res.broken_count[-1].sum())} bonds broken at the end")
    columns = np.column_stack([res.top_displacement, res.wall_normal_force, res.wall_tangential_force,
                               res.broken_count])
    header = ",".join(["top_displacement"] + [f"{w}_normal_force" for w in res.wall_names]
                      + [f"{w}_tangential_force" for w in res.wall_names]
                      + ["broken_tension", "broken_shear_t", "broken_shear_s"])
    np.savetxt(out / "curve.csv", columns, delimiter=",", header=header, comments="")
    plot_force_displacement(res, out / "force_displacement.png")
    broken = res.bond_break_step >= 0
    frags = fragments(tess, ~broken)
    _, percolated = percolation(tess, res.bond_break_step, res.record_every, res.top_displacement)
    print(f"  fragments above 10 % of the mass: {frags.main()} ({', '.join(f'{m:.2f}' for m in frags.mass[:3])}); "
          f"percolation at {percolated:.4g} d ({percolated / res.delta_crit:.2f} delta_crit); "
          f"pattern: {classify_pattern(tess, broken, None)}; "
          f"damage zone width {damage_zone_width(tess, broken):.3g} d")
    rotation = _rotation_matrices(res.rotation)
    write_vtu(out / "cells.vtu", cells_mesh(tess, res.displacement, rotation,
                                            cell_data={"displacement": res.displacement,
                                                       "fragment": frags.label}))
    write_vtu(out / "crack.vtu", crack_surface(tess, res.bond_break_step, res.bond_break_mode, res.dt))
    print(f"wrote {out}/curve.csv, force_displacement.png, cells.vtu (final state), crack.vtu (broken faces)")
    return 0


def _cmd_reproduce(args) -> int:
    from ._report import write_report
    from ._study import PAPER_ALPHAS, run_study

    alphas = PAPER_ALPHAS if args.alphas is None else tuple(np.radians(args.alphas))
    print(f"the paper's study at N = {args.cells}, {args.replicates} replicate(s), alphas "
          f"{np.round(np.degrees(alphas), 1).tolist()} deg, sizes {args.sizes or []}")
    study = run_study(args.cells, args.replicates, alphas=alphas, sizes=tuple(args.sizes or ()))
    command = " ".join(["jaxcrush reproduce"] + sys.argv[2:]) if args.command_line is None else args.command_line
    path = write_report(study, args.out, command=command)
    print(f"wrote {path} and the figures in {args.out} ({study.wall_time:.0f} s)")
    return 0


def _rotation_matrices(rotvec: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="jaxcrush", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="the default job: a diametral crushing test of the default grain")
    run.add_argument("--cells", type=int, default=DEFAULT_CELLS, help="number of Voronoi cells")
    run.add_argument("--seed", type=int, default=0, help="random seed of the tessellation")
    run.add_argument("--case", choices=["A", "B"], default="A", help="the paper's material case")
    run.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    run.add_argument("--max-displacement", type=float, default=6e-3, help="stop after this top-wall travel (d)")
    run.add_argument("--out", default="out", help="output directory")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)
    rep = sub.add_parser("reproduce", help="the paper's numerical study: figures and report.md with a "
                                           "verdict per claim")
    rep.add_argument("--cells", type=int, default=500, help="cells per grain")
    rep.add_argument("--replicates", type=int, default=3, help="replicate tessellations (seeds 0, 1, ...)")
    rep.add_argument("--alphas", type=float, nargs="+", default=None,
                     help="lateral-contact half angles in degrees (default: 0 to 60 in steps of 10)")
    rep.add_argument("--sizes", type=int, nargs="+", default=None, help="N of the size sweep (alpha = 0, case A)")
    rep.add_argument("--out", default="reproduction", help="output directory")
    rep.add_argument("--command-line", default=None, help=argparse.SUPPRESS)
    rep.set_defaults(func=_cmd_reproduce)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        print(f"jaxcrush: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
