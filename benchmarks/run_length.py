"""How a study run's end depends on its run length (issue 27, claims 3, 6 and 12): one scene of
the reproduction study run with the study's run control (to 5 % of Fmax) but a later
displacement cap, its summary as the study would give it, and the crack pattern both at the
study's cap and at the end of the longer run.

    PYTHONPATH=. python benchmarks/run_length.py --scene alpha --alpha 60 --seed 2 --cap 1.2e-2
    PYTHONPATH=. python benchmarks/run_length.py --scene four --shift 1 --zeta0 0.000908 --seed 1 --cap 1.2e-2
    PYTHONPATH=. python benchmarks/run_length.py --case B --bond-damping implicit --alpha 0 --picture /tmp/b.png
    PYTHONPATH=. python benchmarks/run_length.py --alpha 60 --cap 6e-3 --mu-walls 0
    PYTHONPATH=. python benchmarks/run_length.py --alpha 60 --cap 6e-3 --bond-damping explicit --max-iter 200
    PYTHONPATH=. python benchmarks/run_length.py --alpha 60 --cap 6e-3 --bond-forces points
    PYTHONPATH=. python benchmarks/run_length.py --alpha 60 --cap 6e-3 --param velocity=5e-5 --param damping=0.3
    PYTHONPATH=. python benchmarks/run_length.py --alpha 60 --cap 6e-3 --strong-contacts 10
    PYTHONPATH=. python benchmarks/run_length.py --alpha 60 --cap 6e-3 --points-per-face 0

(``--zeta0``: the unshifted four-contact run's delta_crit for that seed, from the study's
runs table). It also prints, at the study's cap and at the end, how many parts above 10 % of
the mass the grain has if ligaments of up to each of several fractions of the section d x h
count as cut (the study's rule cuts at ``fragments.LIGAMENT``): how strongly the pieces are
still joined; ``--picture`` draws the run as the study's scene pictures do.
``--strong-contacts F`` makes the bonds (normal and tangential strength) within
``--strong-radius`` of every wall's contact line F times stronger (``near_walls``), as
``contact_crush.py`` does for the diametral test: whether the crushing under the contacts sets
the pace after the peak. ``--points-per-face K`` sets ``Scene.points_per_face`` (1, 3, 4 or 0,
every vertex of the face): whether how the broken faces' contacts are sampled sets it.
"""

from __future__ import annotations

import argparse
import math
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxcrush as jc  # noqa: E402
from jaxcrush.grain.fragments import LIGAMENT  # noqa: E402
from jaxcrush.study.analysis import broken_before, classify_pattern  # noqa: E402
from jaxcrush.study.pictures import draw_scene  # noqa: E402
from jaxcrush.study.study import summarise  # noqa: E402

from _machine import describe_machine  # noqa: E402


def near_walls(scene, xy: np.ndarray, radius: float) -> np.ndarray:
    """``[n]`` bool: points ``xy [n, 2]`` of the cross-section (d = 1, centred) within
    ``radius`` of a wall's contact line with the undeformed grain, -d/2 times its normal."""
    lines = np.array([[-0.5 * w.normal[0], -0.5 * w.normal[1]] for w in scene.walls])
    return (np.hypot(*(xy[:, None, :] - lines[None]).transpose(2, 0, 1)) < radius).any(axis=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scene", choices=["alpha", "four"], default="alpha")
    ap.add_argument("--alpha", type=float, default=60.0, help="degrees (alpha scenes; 0: the diametral one)")
    ap.add_argument("--shift", type=float, default=1.0, help="the four-contact laterals' gap, in zeta0")
    ap.add_argument("--zeta0", type=float, default=None, help="four-contact scenes: zeta0 (d)")
    ap.add_argument("--study-cap", type=float, default=6e-3, help="the study's displacement cap (d)")
    ap.add_argument("--cap", type=float, default=1.2e-2, help="this run's displacement cap (d)")
    ap.add_argument("--case", choices=["A", "B"], default="A")
    ap.add_argument("--bond-damping", choices=["explicit", "implicit"], default=None,
                    help="Scene.bond_damping (default: the case's)")
    ap.add_argument("--max-iter", type=int, default=None,
                    help="the solver's iterations per step (default: the scene's default solver's)")
    ap.add_argument("--bond-forces", choices=["points", "energy"], default=None,
                    help="Scene.bond_forces (default: the case's)")
    ap.add_argument("--mu-walls", type=float, default=None,
                    help="the walls' friction coefficient (default: the case's, Params.for_case)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="a scalar Params field set for this run (repeatable), e.g. velocity=5e-5")
    ap.add_argument("--strong-contacts", type=float, default=None, metavar="F",
                    help="the bonds near the walls' contact lines F times stronger")
    ap.add_argument("--strong-radius", type=float, default=0.1, help="that zone about each contact line (d)")
    ap.add_argument("--points-per-face", type=int, default=None, choices=(0, 1, 3, 4), metavar="K",
                    help="Scene.points_per_face (0: every vertex; default: the scene's)")
    ap.add_argument("--picture", default=None, help="PNG path: the run drawn as a study scene picture")
    args = ap.parse_args()
    describe_machine()
    tess = jc.tessellate_cylinder(args.cells, seed=args.seed)
    if args.scene == "four":
        if args.zeta0 is None:
            ap.error("--scene four needs --zeta0")
        alpha, shift = math.pi / 4, args.shift
        scene = jc.Scene.four_contacts(alpha, args.case, gap=shift, gap_unit="zeta0").with_zeta0(args.zeta0)
    else:
        alpha, shift = math.radians(args.alpha), 0.0
        scene = jc.Scene.three_contacts(alpha, args.case) if alpha else jc.Scene.diametral(args.case)
    if args.bond_damping is not None:
        scene = scene.replace(bond_damping=args.bond_damping)  # the solver default follows
    if args.bond_forces is not None:
        scene = scene.replace(bond_forces=args.bond_forces)
    if args.points_per_face is not None:
        scene = scene.replace(points_per_face=args.points_per_face)
    if args.max_iter is not None:
        scene = scene.replace(solver=jc.default_solver(args.case, scene.bond_damping, max_iter=args.max_iter))
    t0 = time.perf_counter()
    changes = {} if args.mu_walls is None else {"mu_walls": args.mu_walls}
    for item in args.param:
        name, _, value = item.partition("=")
        changes[name] = float(value)
    params = jc.Params.for_case(args.case, **changes)
    strong = ""
    if args.strong_contacts is not None:
        zone = near_walls(scene, tess.face_centroid[:, :2], args.strong_radius)
        strength = np.where(zone, args.strong_contacts * params.sigma_n, params.sigma_n)
        params = params.replace(sigma_n=strength, sigma_t=np.where(zone, args.strong_contacts * params.sigma_t,
                                                                   params.sigma_t))
        strong = f", bonds within {args.strong_radius:g} d of the contacts x{args.strong_contacts:g} ({int(zone.sum())})"
    res = jc.simulate(tess, scene, params, stop_after_peak=0.05, max_displacement=args.cap, progress=False)
    s = summarise(tess, res, args.scene, args.case, alpha, args.seed, shift)
    pattern_alpha = None if (args.scene == "alpha" and alpha == 0) else alpha
    at_cap = int(np.searchsorted(res.top_displacement, args.study_cap))
    study_end = broken_before(res.bond_break_step, (at_cap + 1) * res.record_every)
    print(f"{args.scene} alpha {math.degrees(alpha):g} deg shift {shift:g} seed {args.seed} mu_walls "
          f"{params.mu_walls:g}{''.join(f', {p}' for p in args.param)}{strong}, {scene.bond_forces} bond forces, {scene.bond_damping} dashpots, {scene.points_per_face} points per face, {scene.solver.method} {scene.solver.max_iter} "
          f"relaxation {scene.solver.relaxation:g}: {res.status} at "
          f"{res.top_displacement[-1]:.4g} d after {res.steps} steps ({time.perf_counter() - t0:.0f} s); Fmax "
          f"{s.fmax:.4g}, delta_crit {s.delta_crit:.4g}; percolation {s.percolation:.4g} d "
          f"({s.percolation / s.delta_crit:.2f} delta_crit); broken {int(np.sum(res.bond_break_step >= 0))}")
    print(f"pattern at the study's cap ({args.study_cap:g} d): "
          f"{classify_pattern(tess, study_end, pattern_alpha)}; at the end: {s.pattern}")
    ligaments = (0.0, LIGAMENT, 0.2, 0.3, 0.5)
    for moment, broken in (("the study's cap", study_end), ("the end", res.bond_break_step >= 0)):
        counts = [jc.parts(tess, ~broken, ligament=lig).main() for lig in ligaments]
        print(f"parts above 10 % at {moment}, ligaments cut up to " +
              ", ".join(f"{lig:g}: {c}" for lig, c in zip(ligaments, counts)) + " of the section")
    if args.picture:
        draw_scene([s], args.picture)
        print(f"picture: {args.picture}")


if __name__ == "__main__":
    main()
