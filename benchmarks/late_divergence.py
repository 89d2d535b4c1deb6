"""The late divergence of long case-A runs (docs/reproduction/README.md): run a three-contact
scene to a top displacement just before the blow-up, then step it one step at a time and print,
per step, the kinetic energy, the fastest and the fastest-spinning cell (its volume and intact
bonds), the solver's residual, the largest overlap and the broken bonds.

    PYTHONPATH=. python benchmarks/late_divergence.py --cells 500 --seed 0 --alpha 60 --until 4.55e-3 --steps 110

(the study's run control: to 5 % of Fmax or the 6e-3 d cap; that run diverges at step 2183).
``--bond-forces points`` and ``--dt-safety 0.45`` test the bond-force model and the time step.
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
    ap.add_argument("--until", type=float, default=4.55e-3, help="top displacement (d) of the snapshot")
    ap.add_argument("--steps", type=int, default=110, help="steps taken one at a time from there")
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
    for _ in range(args.steps):
        state, info = step(scene, model, params, state)
        speed = np.linalg.norm(np.asarray(state.velocity), axis=1)
        spin = np.linalg.norm(np.asarray(state.angular_velocity), axis=1)
        intact = np.asarray(state.bond_intact)
        c, s = int(np.argmax(speed)), int(np.argmax(spin))
        bonds = int(np.sum(intact & np.any(owner == s, axis=1)))
        print(f"step {int(state.step)}: KE {float(kinetic_energy(model, state)):.3e}, fastest cell {c} "
              f"(volume {tess.volume[c]:.2e}) {speed[c]:.3e} d/tau, fastest-spinning cell {s} (volume "
              f"{tess.volume[s]:.2e}, {bonds} intact bonds) {spin[s]:.3e} rad/tau, residual "
              f"{float(info.residual):.2e}, overlap {float(info.penetration):.2e} d, broken {int(np.sum(~intact))}",
              flush=True)
        if not np.isfinite(speed).all():
            break


if __name__ == "__main__":
    main()
