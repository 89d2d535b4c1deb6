"""The ``jaxcrush`` command line."""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

from ._export import cells_mesh, write_vtu
from ._tessellation import tessellate_cylinder

DEFAULT_CELLS = 500


def _cmd_run(args) -> int:
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tess = tessellate_cylinder(args.cells, seed=args.seed)
    elapsed = time.perf_counter() - t0
    print(f"tessellated the default grain (prism d=1, t=0.5, 290 sides) in {elapsed:.2f} s")
    for key, value in tess.stats().items():
        print(f"  {key:>20}: {value:.6g}" if isinstance(value, float) else f"  {key:>20}: {value}")
    path = out / "grain.vtu"
    write_vtu(path, cells_mesh(tess))
    print(f"wrote {path}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="jaxcrush", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="the default job: tessellate the default grain and write it")
    run.add_argument("--cells", type=int, default=DEFAULT_CELLS, help="number of Voronoi cells")
    run.add_argument("--seed", type=int, default=0, help="random seed of the tessellation")
    run.add_argument("--out", default="out", help="output directory")
    run.set_defaults(func=_cmd_run)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        print(f"jaxcrush: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
