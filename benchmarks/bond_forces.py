"""The two bond-force models of case A side by side: "points" (the forces at the seeds only, as
the paper writes them; not conservative with tangential springs) and "energy" (the exact
gradient of the same bond energy: conservative).

    python benchmarks/bond_forces.py [--cells 200] [--seeds 0 1] [--variants points/implicit energy/implicit energy/explicit]
                                     [--scene alpha0] [--json LOG]

Per seed and variant (bond forces / dashpots) the default run of the scene (diametral: alpha0;
three contacts at 60 deg: alpha60) to its stop: Fmax, delta_crit, steps, the bonds broken by
the peak and at the end, the energy created by the scheme, (kinetic + elastic + dissipated -
work) / work, at the peak and its largest value over the records, and the fragments above
10 % of the mass at the end. ``--cracks PNG`` draws each run's broken faces (the crack
surface, coloured by break time, seen along the axis) side by side with pyvista (not a
dependency: ``pip install pyvista``; it renders off-screen).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

import jaxcrush as jc

from _machine import describe_machine


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cells", type=int, default=200)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--scene", default="alpha0", choices=["alpha0", "alpha60"])
    ap.add_argument("--variants", nargs="+", default=["points/implicit", "energy/implicit", "energy/explicit"])
    ap.add_argument("--json", help="append one JSON line per run")
    ap.add_argument("--cracks", help="write a picture of every run's broken faces to this PNG")
    args = ap.parse_args()
    machine = describe_machine()
    print(machine, flush=True)
    print("| N | seed | bond forces / dashpots | Fmax | delta_crit | steps | s | broken by the peak | at the end "
          "| created / work at the peak | largest | fragments > 10 % |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    cracks = []
    for seed in args.seeds:
        tess = jc.tessellate_cylinder(args.cells, seed=seed)
        for variant in args.variants:
            forces, damping = variant.split("/")
            terms = dict(bond_forces=forces, bond_damping=damping)
            scene = (jc.Scene.diametral("A", **terms) if args.scene == "alpha0"
                     else jc.Scene.three_contacts(math.pi / 3, "A", **terms))
            t0 = time.perf_counter()
            r = jc.simulate(tess, scene, progress=False)
            seconds = time.perf_counter() - t0
            work = np.maximum(np.abs(r.work), 1e-300)
            created = (r.kinetic_energy + r.elastic_energy + r.dissipated_energy - r.work) / work
            peak = int(np.argmax(r.wall_normal_force[:, 0]))
            main_fragments = jc.fragments(tess, r.bond_break_step < 0).main()
            row = dict(cells=args.cells, seed=seed, scene=args.scene, variant=variant, fmax=r.fmax,
                       delta_crit=r.delta_crit, steps=r.steps, seconds=seconds,
                       broken_peak=int(r.broken_count[peak].sum()), broken_end=int(r.broken_count[-1].sum()),
                       n_bonds=tess.n_faces, created_peak=float(created[peak]), created_max=float(created.max()),
                       fragments=int(main_fragments), status=r.status, machine=machine.lstrip("# "))
            print(f"| {args.cells} | {seed} | {variant} | {r.fmax:.4e} | {r.delta_crit:.3e} | {r.steps} | {seconds:.0f} | "
                  f"{row['broken_peak']} | {row['broken_end']} of {tess.n_faces} | {row['created_peak']:.3g} | "
                  f"{row['created_max']:.3g} | {main_fragments} |", flush=True)
            if args.json:
                with open(args.json, "a") as f:
                    f.write(json.dumps(row) + "\n")
            cracks.append((f"N = {args.cells}, seed {seed}, {variant}: {row['broken_end']} broken",
                           jc.crack_surface(tess, r.bond_break_step, r.bond_break_mode, r.dt)))
    if args.cracks:
        draw(cracks, args.cracks)


def draw(cracks, path):
    """The crack surfaces ``[(title, meshio mesh)]`` in a row, viewed along the axis."""
    import tempfile

    import pyvista as pv

    from jaxcrush.io.export import write_mesh

    plot = pv.Plotter(off_screen=True, shape=(1, len(cracks)), window_size=(600 * len(cracks), 620))
    with tempfile.TemporaryDirectory() as tmp:
        for i, (title, mesh) in enumerate(cracks):
            plot.subplot(0, i)
            write_mesh(f"{tmp}/{i}.vtu", mesh)
            faces = pv.read(f"{tmp}/{i}.vtu")
            plot.add_mesh(pv.Cylinder(radius=0.5, height=0.5, direction=(0, 0, 1)), style="wireframe",
                          color="gray", opacity=0.2)
            if faces.n_cells:
                plot.add_mesh(faces, scalars="break_time", cmap="viridis")
            plot.add_text(title, font_size=10)
            plot.view_xy()
        plot.screenshot(path)


if __name__ == "__main__":
    main()
