"""The late divergence of long case-A runs (docs/reproduction/README.md): run a three-contact
scene to a top displacement, then step it one step at a time and print, every ``--every``
steps, the kinetic energy, the fastest and the fastest-spinning cell (its volume and intact
bonds), the solver's residual, the largest overlap, the broken bonds and the energy the
contacts dissipated (it must not fall), then a summary.

    PYTHONPATH=. python benchmarks/late_divergence.py --cells 500 --seed 0 --alpha 60 --until 3e-3 --steps 950 --every 25

(the study's run control: to 5 % of Fmax or the 6e-3 d cap; before the face rows took the
gap's exact rate, that run diverged at step 2183: a loose cell that had turned 0.56 rad by
step 1314 spun up while the contacts fed it energy). ``--bond-forces points`` and
``--dt-safety 0.45`` test the bond-force model and the time step.
"""

from __future__ import annotations

import argparse
import math

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import jaxcrush as jc  # noqa: E402
from jaxcrush.dynamics.scan import kinetic_energy  # noqa: E402
from jaxcrush.model.prepare import DT_SAFETY  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--alpha", type=float, default=60.0, help="degrees (0: the diametral scene)")
    ap.add_argument("--bond-forces", choices=["energy", "points"], default="energy")
    ap.add_argument("--dt-safety", type=float, default=DT_SAFETY)
    ap.add_argument("--until", type=float, default=3e-3, help="top displacement (d) of the snapshot")
    ap.add_argument("--steps", type=int, default=950, help="steps taken one at a time from there")
    ap.add_argument("--every", type=int, default=25, help="print every this many steps")
    args = ap.parse_args()
    tess = jc.tessellate_cylinder(args.cells, seed=args.seed)
    scene = (jc.Scene.three_contacts(math.radians(args.alpha), "A", bond_forces=args.bond_forces) if args.alpha
             else jc.Scene.diametral("A", bond_forces=args.bond_forces))
    res = jc.simulate(tess, scene, stop_after_peak=0.05, max_displacement=args.until, dt_safety=args.dt_safety,
                      progress=False)
    print(f"snapshot: {res.status} after {res.steps} steps (dt {res.dt:.4g}), {np.sum(res.bond_break_step >= 0)} "
          f"bonds broken, Fmax {res.fmax:.4g}")
    model, params, _ = jc.init(tess, scene, dt=res.dt, force_dt=True)
    state = jax.tree_util.tree_map(jax.numpy.asarray, res.state)
    step = jax.jit(jc.step, static_argnums=0)
    owner = tess.face_cells
    worst_overlap, most_created, top_spin = 0.0, 0.0, 0.0
    for _ in range(args.steps):
        lost_before = float(state.dissipated)
        state, info = step(scene, model, params, state)
        speed = np.linalg.norm(np.asarray(state.velocity), axis=1)
        spin = np.linalg.norm(np.asarray(state.angular_velocity), axis=1)
        finite = np.isfinite(speed).all() and np.isfinite(spin).all()
        worst_overlap = max(worst_overlap, float(info.penetration))
        most_created = max(most_created, lost_before - float(state.dissipated))
        top_spin = max(top_spin, float(spin.max()))
        if int(state.step) % args.every and finite:
            continue
        intact = np.asarray(state.bond_intact)
        c, s = int(np.argmax(speed)), int(np.argmax(spin))
        bonds = int(np.sum(intact & np.any(owner == s, axis=1)))
        print(f"step {int(state.step)}: KE {float(kinetic_energy(model, state)):.3e}, fastest cell {c} "
              f"(volume {tess.volume[c]:.2e}) {speed[c]:.3e} d/tau, fastest-spinning cell {s} (volume "
              f"{tess.volume[s]:.2e}, {bonds} intact bonds) {spin[s]:.3e} rad/tau, residual "
              f"{float(info.residual):.2e}, overlap {float(info.penetration):.2e} d, broken {int(np.sum(~intact))}, "
              f"dissipated {float(state.dissipated):.5e}", flush=True)
        if not finite:
            break
    print(f"{int(state.step) - res.steps} steps from the snapshot, finite: {finite}; largest overlap "
          f"{worst_overlap:.2e} d, fastest spin {top_spin:.3e} rad/tau, largest drop of the dissipated energy in a "
          f"step {most_created:.2e} (the work by the snapshot {float(res.work[-1]):.3e})")

if __name__ == "__main__":
    main()
