"""The paper's numerical study (host-side driver): every scene it runs, summarised per run.

``run_study`` runs, for each replicate tessellation: the alpha sweep (2 contacts at alpha = 0,
3 contacts above) for cases A and B, the size sweep at alpha = 0 (case A), and the 4-contact
runs (case A): all walls touching, then the laterals shifted by zeta0 (the top displacement
at the unshifted peak) and by 0.1 zeta0, all as ensembles. Each run is reduced to a
``RunSummary`` on the host; its Fmax and delta_crit are those of the first peak
(``first_peak``; zeta0 too, where ``Scene(gap_unit="zeta0")`` takes the global maximum of the
run, which ends at the first force drop by default).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import time
import zipfile
from collections.abc import Callable, Sequence

import numpy as np

from .._result import FIRST_PEAK_DROP, RunControl, check_window, force_jitter, moving_mean
from .._scene import _BOND_DAMPING as BOND_DAMPING, _COEFFICIENTS as COEFFICIENTS, Scene, Solver, default_solver
from .._scene import check_mass_scaling
from ..grain.tessellation import tessellate_cylinder
from ..run.ensemble import Member, simulate_ensemble
from .analysis import broken_before, classify_pattern, damage_zone_width, percolation

__all__ = ["PAPER_ALPHAS", "PARTIAL_STUDY", "RunSummary", "Study", "run_key", "run_study", "study_solvers"]

PAPER_ALPHAS = tuple(k * math.pi / 18 for k in range(7))  # 0 to pi/3 in steps of pi/18
PARTIAL_STUDY = "study.partial.npz"  # an interrupted study's finished runs, in its output directory


@dataclasses.dataclass
class RunSummary:
    """One run, reduced. ``kind``: "alpha", "size" or "four" (4 contacts, ``shift`` in units
    of zeta0). Curves: ``top_displacement [T]``, ``wall_normal_force [T, n_walls]`` (columns
    ``wall_names``), ``broken [T]``. Crack: ``pattern``, ``percolation`` (top displacement, d;
    nan if none), ``damage_width`` (d), ``first_break`` (top displacement of the first break),
    ``first_break_xy [m, 2]`` (centroids of the faces broken in the first record with breaks),
    ``peak_broken_xy [m, 2]`` (faces broken by the peak), ``break_record [n_bonds]`` (the
    record in which each bond broke, -1 if it held; None in studies saved before it was kept):
    with the tessellation, regenerated from ``n_cells`` and ``replicate`` (its seed), the
    pictures of ``study.pictures``."""

    kind: str
    case: str
    alpha: float
    n_cells: int
    replicate: int
    shift: float
    fmax: float
    delta_crit: float
    n_bonds: int
    status: str
    wall_names: tuple
    top_displacement: np.ndarray
    wall_normal_force: np.ndarray
    broken: np.ndarray
    pattern: str
    percolation: float
    damage_width: float
    first_break: float
    first_break_xy: np.ndarray
    peak_broken_xy: np.ndarray
    horizontal_displacement: np.ndarray  # [n_cells] final x displacement (figure "pipi")
    centroid_xy: np.ndarray  # [n_cells, 2]
    wall_time: float
    break_record: np.ndarray | None = None

    @property
    def peak(self) -> int:
        """The record of the (first) peak, at ``delta_crit``."""
        return int(np.searchsorted(self.top_displacement, self.delta_crit))

    @property
    def force_jitter(self) -> float:
        """The loading force's record-to-record scatter on the way to the first peak of its
        records, relative to the force there (``jaxcrush.Result.force_jitter``), whatever the
        peak window."""
        force = self.wall_normal_force[:, self.wall_names.index("top")]
        return force_jitter(self.top_displacement, force, first_peak(force, self.broken))


@dataclasses.dataclass
class Study:
    """All runs of ``run_study`` and how it was called."""

    cells: int
    replicates: int
    alphas: tuple
    sizes: tuple
    runs: list
    wall_time: float
    command: str = ""  # the command line that ran it, if any (shown in the report)
    cases: tuple = ("A", "B")  # the alpha sweep's material cases
    max_displacement: float = RunControl.max_displacement  # every run's cap on the top displacement (d)
    bond_damping: str | None = None  # every run's Scene.bond_damping (None: each case's default)
    coefficients: str = "float64"  # every run's Solver.coefficients
    mass_scaling: float = 1.0  # every run's Scene.mass_scaling (1: the faithful masses)
    # Per case, the solver settings its runs used (``study_solvers``); None: not recorded
    # (studies saved before 2026-12-24).
    solvers: dict | None = None

    def configuration(self) -> dict:
        """What decides which runs the study has (``run_study``'s arguments): two studies
        with the same configuration run the same scenes on the same grains."""
        return dict(cells=self.cells, replicates=self.replicates, alphas=[float(a) for a in self.alphas],
                    sizes=[int(n) for n in self.sizes], cases=list(self.cases),
                    max_displacement=float(self.max_displacement), bond_damping=self.bond_damping,
                    coefficients=self.coefficients, mass_scaling=float(self.mass_scaling), solvers=self.solvers)

    def replace_runs(self, runs, **changes) -> "Study":
        """A copy with ``runs`` (and any other field in ``changes``)."""
        return dataclasses.replace(self, runs=list(runs), **changes)

    def select(self, **match) -> list:
        return [r for r in self.runs if all(getattr(r, k) == v for k, v in match.items())]

    def size_sweep(self) -> list:
        """The size sweep's runs with, at the study's own N, its diametral case-A runs (the same
        grains and scene a size run at that N would have)."""
        return self.select(kind="size") + self.select(kind="alpha", case="A", alpha=0.0)

    def reanalysed(self) -> "Study":
        """A copy whose runs' crack measures (pattern, percolation, damage width) are those of
        today's rules (``analysis``), recomputed from each run's break records on its
        regenerated tessellation; runs saved without break records keep theirs."""
        grain = _grains()

        def again(r):
            if r.break_record is None:
                return r
            return dataclasses.replace(r, **crack_measures(grain(r), r.break_record, r.top_displacement,
                                                           _scene_alpha(r.kind, r.alpha)))

        return self.replace_runs([again(r) for r in self.runs])

    def with_peak_window(self, window: int) -> "Study":
        """A copy whose runs' Fmax, delta_crit and faces broken by the peak are those of the
        first peak of their loading force's ``window``-record centred moving mean
        (``first_peak``; 1: the records, as run), from the records and the break records on
        the regenerated tessellation. The shifted 4-contact runs keep the zeta0 they ran with.
        Refuses (``ValueError``) a study with runs saved without break records."""
        if check_window(window) == 1:
            return self
        missing = [run_key(r) for r in self.runs if r.break_record is None]
        if missing:
            raise ValueError(f"a peak window of {window} records needs every run's break records; runs {missing[:3]} "
                             f"{'and more ' if len(missing) > 3 else ''}were saved without them")
        grain = _grains()

        def again(r):
            return dataclasses.replace(r, **peak_measures(grain(r), r.wall_names, r.wall_normal_force, r.broken,
                                                          r.top_displacement, r.break_record, window))

        return self.replace_runs([again(r) for r in self.runs])

    def save(self, path) -> None:
        """Write the study to ``path`` (.npz, no pickles), atomically; ``Study.load`` reads it."""
        meta = {k: getattr(self, k) for k in ("cells", "replicates", "alphas", "sizes", "wall_time", "command",
                                               "cases", "max_displacement", "bond_damping", "coefficients", "mass_scaling",
                                               "solvers")}
        arrays = {"meta": np.array(json.dumps(meta))}
        for i, run in enumerate(self.runs):
            for field in dataclasses.fields(RunSummary):
                value = getattr(run, field.name)
                if value is None:
                    continue
                arrays[f"{i}/{field.name}"] = np.asarray(list(value) if field.name == "wall_names" else value)
        path = pathlib.Path(path)
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path) -> "Study":
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                count = len({k.split("/")[0] for k in data.files if k != "meta"})
                # Fields added later (with a default) may be absent from older studies.
                runs = [RunSummary(**{f.name: _restore(f.name, data[f"{i}/{f.name}"])
                                      for f in dataclasses.fields(RunSummary) if f"{i}/{f.name}" in data.files
                                      or f.default is dataclasses.MISSING}) for i in range(count)]
        except (OSError, EOFError, KeyError, ValueError, TypeError, zipfile.BadZipFile) as err:
            raise ValueError(f"{path} is not a study written by Study.save ({err})") from None
        # Studies saved before the cases were kept: the cases of their alpha sweep.
        cases = meta.get("cases") or sorted({r.case for r in runs if r.kind == "alpha"})
        # Studies saved before the cap was kept ran with the default, which has not changed.
        return cls(cells=meta["cells"], replicates=meta["replicates"], alphas=tuple(meta["alphas"]),
                   sizes=tuple(meta["sizes"]), runs=runs, wall_time=meta["wall_time"], command=meta["command"],
                   cases=tuple(cases), max_displacement=meta.get("max_displacement", RunControl.max_displacement),
                   bond_damping=meta.get("bond_damping"), coefficients=meta.get("coefficients", "float64"),
                   mass_scaling=meta.get("mass_scaling", 1.0), solvers=meta.get("solvers"))


def study_solvers(cases: Sequence[str], bond_damping: str | None, coefficients: str) -> dict:
    """``{case: settings}``: the contact solver's settings that decide the results of a study's
    runs of each case (its alpha sweep's ``cases`` and case A, which the size sweep and the
    four-contact runs use): the case's ``default_solver`` with the study's bond damping and
    coefficients, without ``kernel`` (every kernel computes the same iterates) and
    ``derivative`` (it changes derivatives only). Kept in the study, so that a resumed study
    refuses to mix runs of different solvers when a default has changed in between."""
    out = {}
    for case in sorted(set(cases) | {"A"}):
        solver = dataclasses.asdict(default_solver(case, bond_damping, coefficients=coefficients))
        out[case] = {k: v for k, v in solver.items() if k not in ("kernel", "derivative")}
    return out


def _checked_solvers(solvers, cases: Sequence[str], coefficients: str) -> dict:
    """``solvers`` (``run_study``'s), refused unless it names a valid solver for every case the
    study runs with the study's coefficients."""
    needed = sorted(set(cases) | {"A"})
    if not isinstance(solvers, dict) or sorted(solvers) != needed:
        raise ValueError(f"solvers must map each of the study's cases {needed} (case A: the size sweep and the "
                         f"four-contact runs) to solver settings, got {solvers!r}")
    for case, settings in solvers.items():
        if not isinstance(settings, dict):
            raise ValueError(f"solvers[{case!r}] must be a dict of Solver fields, got {settings!r}")
        Solver(**settings)  # refuses an unknown field or a bad value
        if settings.get("coefficients", "float64") != coefficients:
            raise ValueError(f"solvers[{case!r}] has coefficients {settings.get('coefficients', 'float64')!r}, "
                             f"the study {coefficients!r}")
    return {case: dict(solvers[case]) for case in needed}


def _restore(name, array):
    if name == "wall_names":
        return tuple(str(x) for x in array)
    if array.ndim:
        return array
    return array.item()


def _grains() -> Callable[["RunSummary"], object]:
    """``grain(run)``: the tessellation a run ran on, regenerated from its N and replicate (once
    per grain); refuses one whose bond count differs from the run's (another version built it)."""
    grains = {}

    def grain(r):
        key = (r.n_cells, r.replicate)
        if key not in grains:
            grains[key] = tessellate_cylinder(r.n_cells, seed=r.replicate)
        if grains[key].n_faces != r.n_bonds:
            raise ValueError(f"run {run_key(r)}: the regenerated grain has {grains[key].n_faces} bonds, the run "
                             f"{r.n_bonds}")
        return grains[key]

    return grain


def first_peak(force: np.ndarray, broken: np.ndarray, drop: float = FIRST_PEAK_DROP) -> int:
    """Index of the first peak of ``force [T]``: the running maximum at the first record where,
    with bonds broken (``broken [T]`` > 0; the start-up transient does not count), the force
    falls below ``drop`` times it (the global maximum if it never does). After the grain has
    split, fragments wedged between frictional walls can carry more than the intact grain
    did; the paper's Fmax is the peak of crack initiation."""
    running = np.maximum.accumulate(force)
    fall = np.flatnonzero((force < drop * running) & (broken > 0))
    end = fall[0] if len(fall) else len(force)
    return int(np.argmax(force[:end]))


def crack_measures(tess, break_record: np.ndarray, top_displacement: np.ndarray, alpha) -> dict:
    """A run's ``pattern``, ``percolation`` (top displacement) and ``damage_width`` at its end
    from ``break_record [n_bonds]`` (the record in which each bond broke, -1 if it held) and
    ``top_displacement [T]``; ``alpha``: the pattern rule's (None for the diametral scene)."""
    final = break_record >= 0
    _, perc = percolation(tess, break_record, 1, top_displacement)
    return dict(pattern=classify_pattern(tess, final, alpha), percolation=perc,
                damage_width=damage_zone_width(tess, final))


def peak_measures(tess, wall_names, wall_normal_force, broken, top_displacement, break_record, window=1) -> dict:
    """A run's ``fmax``, ``delta_crit`` and ``peak_broken_xy`` (the centroids of the faces
    broken by then) at the first peak of its loading ("top") force's ``window``-record moving
    mean, from ``wall_normal_force [T, n_walls]``, ``broken [T]``, ``top_displacement [T]`` and
    ``break_record [n_bonds]`` (the record in which each bond broke, -1 if it held)."""
    force = moving_mean(wall_normal_force[:, wall_names.index("top")], window)
    peak = first_peak(force, broken)
    at_peak = (break_record >= 0) & (break_record <= peak)
    return dict(fmax=float(force[peak]), delta_crit=float(top_displacement[peak]),
                peak_broken_xy=tess.face_centroid[at_peak][:, :2])


def summarise(tess, res, kind, case, alpha, replicate, shift=0.0) -> RunSummary:
    broken_total = res.broken_count.sum(axis=1)
    final = res.bond_break_step >= 0
    first = int(np.argmax(broken_total > 0)) if broken_total.any() else None
    if first is not None:
        first_faces = broken_before(res.bond_break_step, (first + 1) * res.record_every)
        first_xy = tess.face_centroid[first_faces][:, :2]
    else:
        first_xy = np.zeros((0, 2))
    break_record = np.where(final, res.bond_break_step // res.record_every, -1).astype(np.int32)
    return RunSummary(
        kind=kind, case=case, alpha=alpha, n_cells=tess.n_cells, replicate=replicate, shift=shift,
        **peak_measures(tess, res.wall_names, res.wall_normal_force, broken_total, res.top_displacement, break_record),
        n_bonds=tess.n_faces, status=res.status,
        wall_names=res.wall_names, top_displacement=res.top_displacement,
        wall_normal_force=res.wall_normal_force, broken=broken_total,
        **crack_measures(tess, break_record, res.top_displacement, _scene_alpha(kind, alpha)),
        first_break=float(res.top_displacement[first]) if first is not None else float("nan"),
        first_break_xy=first_xy,
        horizontal_displacement=res.displacement[:, 0], centroid_xy=tess.centroid[:, :2],
        wall_time=res.wall_time, break_record=break_record,
    )


def run_key(run: RunSummary) -> tuple:
    """What identifies a run within a study: ``(kind, case, alpha, n_cells, replicate, shift)``."""
    return _key(run.kind, run.case, run.alpha, run.n_cells, run.replicate, run.shift)


def _key(kind, case, alpha, n_cells, replicate, shift) -> tuple:
    return (kind, case, float(alpha), int(n_cells), int(replicate), float(shift))


def _scene_alpha(kind, alpha):
    return None if (kind != "four" and alpha == 0) else alpha


def run_study(cells: int, replicates: int, alphas: Sequence[float] = PAPER_ALPHAS, sizes: Sequence[int] = (),
              four_alpha: float = math.pi / 4, cases: Sequence[str] = ("A", "B"), log: Callable[[str], None] = print,
              batch_size: int | None = None, max_displacement: float = RunControl.max_displacement,
              bond_damping: str | None = None, coefficients: str = "float64", mass_scaling: float = 1.0,
              solvers: dict | None = None, previous: Sequence[RunSummary] = (), on_summary: Callable[[RunSummary], None] | None = None, **run_control) -> Study:
    """Run the study; ``cases``: the alpha sweep's material cases; ``sizes`` adds the size
    sweep (alpha = 0, case A) at those N; ``max_displacement``: every run's cap on the top
    displacement (d; a run also stops once the force has fallen to 5 % of its peak);
    ``bond_damping``: every scene's ``Scene.bond_damping`` (None: each case's default, implicit
    in both; "explicit", the paper's scheme, takes ~8x the iteration-steps in case B: what it
    costs and how far it moves Fmax, benchmarks/RESULTS.md, "Case B: time step and iterations");
    ``coefficients``: every scene's ``Solver.coefficients``; ``mass_scaling``: every scene's
    ``Scene.mass_scaling`` (1: the faithful masses; 2 halves every run's steps: how far that
    moves the results, benchmarks/RESULTS.md, "Mass scaling"); ``solvers``: per case, the solver
    settings its runs take (``study_solvers``'s form, e.g. those an interrupted study recorded,
    so that its resumed runs use its solvers after a default has changed); None:
    ``study_solvers(cases, bond_damping, coefficients)``, each case's default solver. The study
    keeps them.

    ``previous``: runs of an interrupted study with the same configuration
    (``Study.configuration``), kept as they are and not run again (matched by ``run_key``;
    ``simulate_ensemble``'s ``skip``, so the others run as they would have with them);
    ``on_summary`` is called with each run as it finishes (to keep a partial study), in the
    order they finish. The study's ``wall_time`` counts this call only.

    Every run is a member of ``simulate_ensemble`` (``batch_size`` members vmapped together,
    default one per device, sharded over the devices), in two passes: first the alpha sweep,
    the unshifted 4-contact runs and the size sweep, then the shifted 4-contact runs, whose
    zeta0 is the first peak of their grain's unshifted run. ``run_control``: the run control
    of ``simulate_ensemble`` (``dt_safety``, ``processes``, ...).
    """
    if not (isinstance(cells, int) and cells >= 20):
        raise ValueError(f"cells must be an integer >= 20, got {cells!r}")
    if not (isinstance(replicates, int) and replicates >= 1):
        raise ValueError(f"replicates must be an integer >= 1, got {replicates!r}")
    alphas = tuple(float(a) for a in alphas)
    bad = [a for a in alphas if not (0 <= a < math.pi / 2)]
    if bad or not alphas:
        raise ValueError(f"alphas must be a non-empty list in [0, pi/2) radians, got {list(alphas)}")
    cases = tuple(cases)
    if not cases or any(c not in ("A", "B") for c in cases) or len(set(cases)) != len(cases):
        raise ValueError(f"cases must be a non-empty list of distinct cases from ('A', 'B'), got {list(cases)}")
    for n in sizes:
        if not (isinstance(n, int) and n >= 20):
            raise ValueError(f"sizes must be integers >= 20, got {list(sizes)}")
    if not (batch_size is None or (isinstance(batch_size, int) and batch_size >= 1)):
        raise ValueError(f"batch_size must be None or an integer >= 1, got {batch_size!r}")
    RunControl(max_displacement=max_displacement)  # refuses a bad cap before any work
    if bond_damping not in (None, *BOND_DAMPING):
        raise ValueError(f"bond_damping must be None (each case's default) or one of {BOND_DAMPING}, "
                         f"got {bond_damping!r}")
    if coefficients not in COEFFICIENTS:
        raise ValueError(f"coefficients must be one of {COEFFICIENTS}, got {coefficients!r}")
    mass_scaling = check_mass_scaling(mass_scaling)

    solvers = study_solvers(cases, bond_damping, coefficients) if solvers is None else _checked_solvers(
        solvers, cases, coefficients)

    def settings(case):
        """The scene settings every run of ``case`` shares."""
        out = {} if bond_damping is None else {"bond_damping": bond_damping}
        return dict(out, solver=Solver(**solvers[case]), mass_scaling=mass_scaling)

    # Run on until the force has all but vanished: the crack percolates after the peak.
    control = dict(progress=False, stop_after_peak=0.05, batch_size=batch_size, max_displacement=max_displacement,
                   **run_control)
    t0 = time.perf_counter()

    kept = {run_key(r): r for r in previous}

    def run(members):
        """``members``: ``(tessellation, scene, (kind, case, alpha, replicate, shift))``."""
        out = [kept.get(_key(kind, case, alpha, tess.n_cells, rep, shift))
               for tess, _, (kind, case, alpha, rep, shift) in members]
        skip = [i for i, summary in enumerate(out) if summary is not None]

        def done(i, res):
            tess, _, (kind, case, alpha, rep, shift) = members[i]
            out[i] = summary = summarise(tess, res, kind, case, alpha, rep, shift)
            log(f"  {kind:5s} case {case} alpha {math.degrees(alpha):5.1f} deg N={tess.n_cells} rep {rep}"
                f"{f' shift {shift:g} zeta0' if kind == 'four' else ''}: Fmax {summary.fmax:.4g}, delta_crit "
                f"{summary.delta_crit:.3g}, {summary.pattern}, {res.wall_time:.0f} s")
            if on_summary is not None:
                on_summary(summary)

        if skip:
            log(f"  {len(skip)} of {len(members)} runs kept from before, {len(members) - len(skip)} to run")
        if len(skip) < len(members):
            # The kept runs stay in the ensemble (not run): the others get the time step and
            # batches they would have had in an uninterrupted study.
            simulate_ensemble([Member(t, s, label=dict(zip(("kind", "case", "alpha", "replicate", "shift"), tag)))
                               for t, s, tag in members], on_result=done, skip=skip, **control)
        return out

    grains = [tessellate_cylinder(cells, seed=rep) for rep in range(replicates)]
    first = []
    for rep, tess in enumerate(grains):
        for case in cases:
            for alpha in alphas:
                scene = (Scene.diametral(case, **settings(case)) if alpha == 0
                         else Scene.three_contacts(alpha, case, **settings(case)))
                first.append((tess, scene, ("alpha", case, alpha, rep, 0.0)))
        first.append((tess, Scene.four_contacts(four_alpha, "A", **settings("A")), ("four", "A", four_alpha, rep, 0.0)))
        # At the study's own N the alpha sweep's diametral case-A run is the size run.
        first += [(tessellate_cylinder(n, seed=rep), Scene.diametral("A", **settings("A")), ("size", "A", 0.0, rep, 0.0))
                  for n in sizes if n != cells]
    runs = run(first)
    zeta0 = {r.replicate: r.delta_crit for r in runs if r.kind == "four"}
    runs += run([(grains[rep],
                  Scene.four_contacts(four_alpha, "A", gap=shift, gap_unit="zeta0", **settings("A")).with_zeta0(zeta0[rep]),
                  ("four", "A", four_alpha, rep, shift)) for rep in range(replicates) for shift in (1.0, 0.1)])
    return Study(cells=cells, replicates=replicates, alphas=alphas, sizes=tuple(sizes), runs=runs,
                 wall_time=time.perf_counter() - t0, cases=cases, max_displacement=max_displacement,
                 bond_damping=bond_damping, coefficients=coefficients, mass_scaling=mass_scaling,
                 solvers=solvers)
