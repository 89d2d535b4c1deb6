"""The ``jaxcrush`` command line."""

from __future__ import annotations

import argparse
import functools
import pathlib
import sys
import time

import numpy as np

from ._result import RunControl, check_window
from ._scene import Scene, check_mass_scaling
from ._version import __version__
from .grain.fragments import fragments
from .grain.tessellation import tessellate_cylinder
from .io.export import cells_mesh, write_mesh
from .io.plot import plot_broken_bonds, plot_force_displacement
from .io.store import write_members
from .run.simulate import simulate
from .study.analysis import (LIGAMENT, broken_before, classify_pattern, crack_surface, damage_zone_width, parts,
                             percolation)

DEFAULT_CELLS = 300


def _cmd_run(args) -> int:
    from .run.ensemble import Member
    from .io.serialise import atomic_write

    RunControl(max_displacement=args.max_displacement)  # refuses a bad value before the tessellation
    scene = Scene.diametral(args.case, dtype=args.dtype)
    out = pathlib.Path(args.out)
    t0 = time.perf_counter()
    tess = tessellate_cylinder(args.cells, seed=args.seed)
    print(f"tessellated the grain (prism d=1, t=0.5, 290 sides, N={tess.n_cells}, "
          f"{tess.n_faces} bonds) in {time.perf_counter() - t0:.2f} s")
    out.mkdir(parents=True, exist_ok=True)
    checkpoint = out / "run.ckpt.h5"
    res = simulate(tess, scene, max_displacement=args.max_displacement, progress=not args.quiet,
                   checkpoint=checkpoint)
    print(f"diametral test, case {args.case}: {res.status} after {res.steps} steps "
          f"(dt = {res.dt:.3g}, {res.wall_time:.1f} s + {res.compile_time:.1f} s compile)")
    print(f"  Fmax = {res.fmax:.5g} k* d^2 at delta_crit = {res.delta_crit:.4g} d; "
          f"{int(res.broken_count[-1].sum())} bonds broken at the end")
    member = Member(tess, scene, label={"cells": args.cells, "seed": args.seed, "case": args.case})
    config = {"command": "run", "cells": args.cells, "seed": args.seed, "case": args.case, "dtype": args.dtype,
              "max_displacement": args.max_displacement}
    atomic_write(out / "results.h5", lambda tmp: write_members(tmp, [("m00000", member, res)], config=config))
    if res.status != "interrupted":
        checkpoint.unlink(missing_ok=True)
    _write_member_outputs(tess, res, out)
    broken = res.bond_break_step >= 0
    frags, split = fragments(tess, ~broken), parts(tess, ~broken)
    _, percolated = percolation(tess, res.bond_break_step, res.record_every, res.top_displacement)
    print(f"  fragments above 10 % of the mass: {frags.main()} ({', '.join(f'{m:.2f}' for m in frags.mass[:3])}); "
          f"parts (ligaments up to {LIGAMENT:g} d x h apart): {split.main()} "
          f"({', '.join(f'{m:.2f}' for m in split.mass[:3])}); percolation at {percolated:.4g} d "
          f"({percolated / res.delta_crit:.2f} delta_crit); "
          f"pattern: {classify_pattern(tess, broken, None)}; "
          f"damage zone width {damage_zone_width(tess, broken):.3g} d")
    print(f"wrote {out}/results.h5, curve.csv, force_displacement.png, broken_bonds.png, cells.vtu (final "
          "state), crack.vtu (broken faces)")
    return 130 if res.status == "interrupted" else 0


def _write_member_outputs(tess, res, out: pathlib.Path, prefix: str = "") -> None:
    """curve.csv (one row per record; units d, tau, k* d^2, k* d^3), the two figures and the
    final state's VTU files of one run."""
    energies = ("kinetic_energy", "elastic_energy", "dissipated_energy", "work")
    columns = np.column_stack([res.top_displacement, res.wall_normal_force, res.wall_tangential_force,
                               res.broken_count, res.time] + [getattr(res, e) for e in energies])
    header = ",".join(["top_displacement"] + [f"{w}_normal_force" for w in res.wall_names]
                      + [f"{w}_tangential_force" for w in res.wall_names]
                      + ["broken_tension", "broken_shear_t", "broken_shear_s", "time"] + list(energies))
    np.savetxt(out / f"{prefix}curve.csv", columns, delimiter=",", header=header, comments="")
    plot_force_displacement(res, out / f"{prefix}force_displacement.png")
    plot_broken_bonds(tess, res, out / f"{prefix}broken_bonds.png")
    frags = fragments(tess, res.bond_break_step < 0)
    rotation = _rotation_matrices(res.rotation)
    write_mesh(out / f"{prefix}cells.vtu", cells_mesh(tess, res.displacement, rotation,
                                                     cell_data={"displacement": res.displacement,
                                                                "fragment": frags.label}))
    write_mesh(out / f"{prefix}crack.vtu", crack_surface(tess, res.bond_break_step, res.bond_break_mode, res.dt))


def _cmd_sweep(args) -> int:
    from .study.sweep import load_toml, run_sweep

    import jax

    cfg = load_toml(args.config)
    if not args.distributed:
        processes = _layout(args)
    elif args.processes not in (None, 1):
        raise ValueError(f"--distributed runs one process per host; --processes must be 1, got {args.processes}")
    else:
        processes = 1
        # CPU processes exchange the records through gloo (no effect on GPUs). Under SLURM
        # jax.distributed finds the coordinator and this process's rank itself.
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=args.coordinator, num_processes=args.num_processes,
                                   process_id=args.process_id)
    try:
        run_sweep(cfg, args.out, resume=args.resume, progress=not args.quiet, processes=processes)
    except KeyboardInterrupt:
        print(f"interrupted: the finished members are in {args.out}, the running batches' checkpoints (single-process "
              f"runs) in {args.out}.checkpoints; rerun with --resume for the rest", file=sys.stderr)
        return 130
    print(f"wrote {args.out}")
    return 0


def _layout(args) -> int:
    """The worker processes of a sweep or study (``--processes``, ``--devices``): by default
    on a CPU with several cores one pinned process per core, the fastest layout measured
    (benchmarks/RESULTS.md, ensembles); on a GPU, or with ``--devices``, this process alone."""
    import jax

    from .run.pool import available_cores

    if args.processes is not None and not args.processes >= 1:
        raise ValueError(f"--processes must be >= 1, got {args.processes}")
    if args.devices is not None:
        if args.processes not in (None, 1):
            raise ValueError(f"--devices runs one process; --processes must be 1 beside it, got {args.processes}")
        _use_host_devices(args.devices)
        return 1
    if args.processes is not None:
        return args.processes
    cores = len(available_cores())
    return cores if cores > 1 and jax.default_backend() == "cpu" else 1


def _add_layout_arguments(parser) -> None:
    """``--processes`` and ``--devices`` (read by ``_layout``)."""
    parser.add_argument("--processes", type=int, default=None,
                        help="worker processes, each pinned to a core (default on a CPU: one per available core)")
    parser.add_argument("--devices", type=int, default=None,
                        help="instead of worker processes, this many XLA host devices in one process")


def _use_host_devices(n: int) -> None:
    """On a CPU, ``n`` XLA host devices in this process, the member axis sharded over them;
    no effect on GPUs."""
    import jax

    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # JAX already in use in this process (e.g. main() from Python)
        print(f"jaxcrush: JAX is already initialised; running on its {len(jax.devices())} device(s)",
              file=sys.stderr)


def _selected(path, key):
    from .io.store import read_store

    _, members = read_store(path)
    if key is None:
        return members
    if key not in members:
        raise ValueError(f"{path}: no member {key!r}; stored: {sorted(members)[:10]}")
    return {key: members[key]}


def _cmd_plot(args) -> int:
    from .io.plot import plot_sweep

    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    members = _selected(args.results, args.member)
    for key, m in members.items():
        res, tess = m.as_result(), m.tessellation()
        plot_force_displacement(res, out / f"{key}_force_displacement.png")
        plot_broken_bonds(tess, res, out / f"{key}_broken_bonds.png")
    # The grid axes: label keys, in grid order, whose values vary (the seeds are replicates).
    labels = [m.label for m in members.values()]
    axes = [k for k in labels[0] if k != "seed" and len({str(lab.get(k)) for lab in labels}) > 1]
    axes.sort(key=lambda k: not all(isinstance(lab.get(k), (int, float)) for lab in labels))  # numeric x first
    if axes and all(isinstance(lab.get(axes[0]), (int, float)) for lab in labels):
        groups = [", ".join(f"{k}={lab.get(k)}" for k in axes[1:]) for lab in labels]
        plot_sweep([lab.get(axes[0]) for lab in labels], [m.scalars["fmax"] for m in members.values()],
                   groups, axes[0], out / "fmax.png")
    print(f"wrote the figures of {len(members)} member(s) in {out}")
    return 0


def _cmd_export(args) -> int:
    if args.frames < 1:
        raise ValueError(f"--frames must be an integer >= 1, got {args.frames}")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for key, m in _selected(args.results, args.member).items():
        res, tess = m.as_result(), m.tessellation()
        rotation = _rotation_matrices(res.rotation)
        write_mesh(out / f"{key}_cells.{args.format}",
                   cells_mesh(tess, res.displacement, rotation,
                              cell_data={"displacement": res.displacement, "fragment": m.fragment_label}))
        _write_crack_series(tess, res, out, key, args.frames, args.format)
    series = "KEY_crack.pvd over VTU files" if args.format == "vtu" else "KEY_crack.xdmf with KEY_crack.h5"
    print(f"wrote {out}: per member the final cells (KEY_cells.{args.format}) and the crack growth as a "
          f"ParaView time series ({series})")
    return 0


def _write_crack_series(tess, res, out, key, frames: int, fmt: str) -> None:
    """Every interior face with a ``broken`` flag at ``frames`` record times: one XDMF time
    series (``fmt="xdmf"``), or VTU files and a ``.pvd`` collection (``fmt="vtu"``)."""
    from .io.export import faces_mesh
    from .io.xdmf import write_xdmf

    index = np.unique(np.linspace(0, len(res.time) - 1, max(1, frames)).round().astype(int))
    times = res.time[index]
    # On step counts, not times: a frame counts the bonds broken in the steps before its record.
    broken = np.stack([broken_before(res.bond_break_step, (r + 1) * res.record_every)
                       for r in index]).astype(np.int8)  # [n_times, n_faces]
    if fmt == "xdmf":
        mesh = faces_mesh(tess, cell_data={"break_mode": res.bond_break_mode})
        order = np.concatenate(mesh.cell_data["face_id"])  # faces_mesh groups faces by vertex count
        write_xdmf(out / f"{key}_crack.xdmf", mesh, times, {"broken": broken[:, order]})
        return
    entries = []
    for i, t in enumerate(times):
        name = f"{key}_crack_{i:04d}.vtu"
        write_mesh(out / name, faces_mesh(tess, cell_data={"broken": broken[i], "break_mode": res.bond_break_mode}))
        entries.append(f'    <DataSet timestep="{t:.9g}" file="{name}"/>')
    (out / f"{key}_crack.pvd").write_text(
        '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
        + "\n".join(entries) + "\n  </Collection>\n</VTKFile>\n")


def _cmd_info(args) -> int:
    from .run.estimate import describe

    RunControl(max_displacement=args.max_displacement)  # refuses a bad value before the tessellation
    print(describe(args.cells, args.seed, args.case, args.dtype, args.max_displacement))
    return 0


def _cmd_reproduce(args) -> int:
    from .study.report import write_report
    from .run.checkpoint import remove_checkpoints
    from .study.study import PAPER_ALPHAS, PARTIAL_STUDY, Study, run_study, study_solvers

    check_window(args.peak_window)  # refuses a bad window before any work
    if args.study is not None:
        # Today's crack rules, applied to the saved break records.
        study = Study.load(args.study).reanalysed()
        print(f"redrawing the report of {args.study} ({len(study.runs)} runs at N = {study.cells})")
        path = write_report(study, args.out, pictures=args.pictures, peak_window=args.peak_window)
        print(f"wrote {path} and the figures in {args.out}")
        return 0
    RunControl(max_displacement=args.max_displacement)  # refuses a bad value before the partial study is read
    check_mass_scaling(args.mass_scaling)
    alphas = PAPER_ALPHAS if args.alphas is None else tuple(np.radians(args.alphas))
    cases = tuple(dict.fromkeys(args.cases))
    sizes = tuple(args.sizes or ())
    command = " ".join(["jaxcrush reproduce"] + sys.argv[2:]) if args.command_line is None else args.command_line
    # Every finished run is kept in the partial study, and the running ones checkpoint about once
    # a minute, so that an interrupted study (Ctrl-C, a session's end) resumes where it stopped;
    # both go once the report is written.
    partial = pathlib.Path(args.out) / PARTIAL_STUDY
    checkpoints = pathlib.Path(args.out) / "checkpoints"
    planned = Study(cells=args.cells, replicates=args.replicates, alphas=alphas, sizes=sizes, runs=[], wall_time=0.0,
                    cases=cases, max_displacement=args.max_displacement, bond_damping=args.bond_damping,
                    coefficients=args.coefficients, mass_scaling=args.mass_scaling,
                    solvers=study_solvers(cases, args.bond_damping, args.coefficients))
    before = None
    if partial.exists():
        if not args.resume:
            raise ValueError(f"{partial} holds an interrupted study; pass --resume to run only its missing runs, "
                             "or remove it")
        before = Study.load(partial)
        if before.solvers is not None:
            # The runs still to do take the solvers of those kept, so that one study has one solver
            # per case even when a default has changed since it started.
            if before.solvers != planned.solvers:
                print(f"the runs to do take the solvers of those kept ({before.solvers}), not today's defaults "
                      f"({planned.solvers})")
            planned = planned.replace_runs([], solvers=before.solvers)
        if before.configuration() != planned.configuration():
            raise ValueError(f"{partial} was written for another study ({before.configuration()}); --resume needs "
                             f"the same arguments ({planned.configuration()})")
    print(f"the paper's study at N = {args.cells}, {args.replicates} replicate(s), cases {' '.join(cases)}, alphas "
          f"{np.round(np.degrees(alphas), 1).tolist()} deg, sizes {list(sizes)}"
          + (f"; {len(before.runs)} runs kept from {partial}" if before else ""))
    kept = list(before.runs) if before else []
    spent = before.wall_time if before else 0.0
    commands = [before.command, command] if before else [command]
    t0 = time.perf_counter()

    def keep(summary):
        kept.append(summary)
        partial.parent.mkdir(parents=True, exist_ok=True)
        planned.replace_runs(kept, wall_time=spent + time.perf_counter() - t0, command="; ".join(commands)).save(partial)

    try:
        study = run_study(args.cells, args.replicates, alphas=alphas, sizes=sizes, cases=cases,
                          batch_size=args.batch_size, max_displacement=args.max_displacement,
                          bond_damping=args.bond_damping, coefficients=args.coefficients,
                          mass_scaling=args.mass_scaling, solvers=planned.solvers,
                          processes=_layout(args), checkpoint_dir=checkpoints,
                          previous=kept.copy(),
                          on_summary=keep)
    except KeyboardInterrupt:
        print(f"interrupted: the {len(kept)} finished runs are in {partial}, the running ones' checkpoints in "
              f"{checkpoints}; rerun the same command with --resume for the rest", file=sys.stderr)
        return 130
    study = study.replace_runs(study.runs, wall_time=spent + study.wall_time, command="; ".join(commands))
    path = write_report(study, args.out, pictures=args.pictures, peak_window=args.peak_window)
    partial.unlink(missing_ok=True)
    remove_checkpoints(checkpoints)
    print(f"wrote {path} and the figures in {args.out} ({study.wall_time:.0f} s)")
    return 0


def _rotation_matrices(rotvec: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


def _add_run_arguments(parser) -> None:
    """The grain and run options of ``run`` and ``info``."""
    parser.add_argument("--cells", type=int, default=DEFAULT_CELLS, help="number of Voronoi cells")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the tessellation")
    parser.add_argument("--case", choices=["A", "B"], default="A", help="the paper's material case")
    parser.add_argument("--dtype", choices=["float64", "float32"], default="float64", help="floating-point precision")
    parser.add_argument("--max-displacement", type=float, default=RunControl.max_displacement,
                        help="stop after this top-wall travel (units of d)")


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser: one subcommand per job."""
    parser = argparse.ArgumentParser(prog="jaxcrush", description=__doc__)
    parser.add_argument("--version", action="version", version=f"jaxcrush {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    # Every option's help shows its default.
    sub.add_parser = functools.partial(sub.add_parser, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    run = sub.add_parser("run", help="the default job: a diametral crushing test of the default grain")
    _add_run_arguments(run)
    run.add_argument("--out", default="out", help="output directory")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_cmd_run)
    sw = sub.add_parser("sweep", help="an ensemble over the grid of a TOML configuration, into an HDF5 store")
    sw.add_argument("config", help="TOML configuration (see docs/config.md)")
    sw.add_argument("--out", default="sweep.h5", help="the HDF5 store")
    sw.add_argument("--resume", action="store_true", help="run only the members missing from --out")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_layout_arguments(sw)
    sw.add_argument("--distributed", action="store_true",
                    help="one process per host through jax.distributed (SLURM detected); docs/cluster.md")
    sw.add_argument("--coordinator", default=None, help="HOST:PORT of process 0 (without SLURM)")
    sw.add_argument("--num-processes", type=int, default=None, help="number of processes (without SLURM)")
    sw.add_argument("--process-id", type=int, default=None, help="this process's rank (without SLURM)")
    sw.set_defaults(func=_cmd_sweep)
    pl = sub.add_parser("plot", help="figures of a results file: per member, and Fmax over the grid")
    pl.add_argument("results", help="an HDF5 store (results.h5 of run, or a sweep's)")
    pl.add_argument("--member", default=None, help="one member's key (default: all)")
    pl.add_argument("--out", default="plots", help="output directory")
    pl.set_defaults(func=_cmd_plot)
    ex = sub.add_parser("export", help="files for ParaView: final cells, crack growth time series")
    ex.add_argument("results", help="an HDF5 store")
    ex.add_argument("--member", default=None, help="one member's key (default: all)")
    ex.add_argument("--frames", type=int, default=20, help="records shown in the crack series (>= 1)")
    ex.add_argument("--format", choices=["vtu", "xdmf"], default="vtu",
                    help="VTU files + .pvd, or XDMF 3 + HDF5 (one file pair per series)")
    ex.add_argument("--out", default="export", help="output directory")
    ex.set_defaults(func=_cmd_export)
    inf = sub.add_parser("info", help="the grain, dt, steps, memory and run-time estimate of a run, before it")
    _add_run_arguments(inf)
    inf.set_defaults(func=_cmd_info)
    rep = sub.add_parser("reproduce", help="the paper's numerical study: figures and report.md with a "
                                           "verdict per claim")
    rep.add_argument("--cells", type=int, default=500, help="cells per grain")
    rep.add_argument("--replicates", type=int, default=3, help="replicate tessellations (seeds 0, 1, ...)")
    rep.add_argument("--alphas", type=float, nargs="+", default=None,
                     help="lateral-contact half angles in degrees (default: 0 to 60 in steps of 10)")
    rep.add_argument("--cases", choices=["A", "B"], nargs="+", default=["A", "B"],
                     help="the material cases of the alpha sweep (the size sweep and the four-contact runs are "
                          "case A's; claims that compare the cases need both)")
    rep.add_argument("--sizes", type=int, nargs="+", default=None, help="N of the size sweep (alpha = 0, case A)")
    rep.add_argument("--max-displacement", type=float, default=RunControl.max_displacement,
                     help="every run's cap on the top displacement, in d (a run also stops at 5 %% of its peak force)")
    rep.add_argument("--bond-damping", choices=["explicit", "implicit"], default=None,
                     help="every run's bond dashpots (default: each case's, implicit in both); 'explicit' is "
                          "the paper's scheme, ~8x the iteration-steps in case B (benchmarks/RESULTS.md)")
    rep.add_argument("--coefficients", choices=["float64", "float32"], default="float64",
                     help="every run's Solver.coefficients: 'float32' rounds the contact rows' coefficients to "
                          "float32 for the solve, up to 2-2.7x faster steps from N ~ 2000 on a CPU core "
                          "(benchmarks/RESULTS.md)")
    rep.add_argument("--mass-scaling", type=float, default=1.0,
                     help="every run's Scene.mass_scaling: 2 makes the stiffest cells heavier for a twice "
                          "longer step, half the steps (default 1: the faithful masses; benchmarks/RESULTS.md, "
                          "\"Mass scaling\")")
    rep.add_argument("--out", default="reproduction", help="output directory")
    _add_layout_arguments(rep)
    rep.add_argument("--batch-size", type=int, default=None,
                     help="members vmapped together (default: one per device; more on a GPU)")
    rep.add_argument("--study", default=None,
                     help="redraw the figures and report.md from a saved study.npz instead of running")
    rep.add_argument("--no-pictures", dest="pictures", action="store_false",
                     help="leave out the one picture per scene (scenes/*.png, most of a --study redraw's time); "
                          "the report's claims then link no pictures")
    rep.add_argument("--peak-window", type=int, default=1,
                     help="the report takes each run's Fmax and delta_crit from the first peak of its loading "
                          "force's moving mean over this many records (odd; default 1: the records); 3 is robust "
                          "to an unconverged solve's jitter (the report's \"force jitter\" column; "
                          "benchmarks/RESULTS.md). study.npz keeps the runs as they ran")
    rep.add_argument("--resume", action="store_true",
                     help="finish an interrupted study: run only the runs missing from the partial study it left "
                          "in --out (the same arguments), with the solvers its kept runs used")
    rep.add_argument("--command-line", default=None, help=argparse.SUPPRESS)
    rep.set_defaults(func=_cmd_reproduce)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        print(f"jaxcrush: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Ctrl-C before anything could be kept (a run keeps what it has once a chunk is done).
        print("jaxcrush: interrupted before any result was complete; nothing was kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
