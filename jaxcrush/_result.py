"""What a run returns: the ``Result`` of one run and the names of its recorded time series."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._checks import check_integer, check_real

__all__ = ["Result", "RunControl", "RECORD_FIELDS", "FIRST_PEAK_DROP", "JITTER_WARNING", "ForceJitterWarning",
           "check_window", "force_jitter", "moving_mean", "peak_index", "rotation_vector"]

# The first peak of a loading force (the paper's Fmax, crack initiation): its running maximum
# at the first record where, with bonds broken, the force falls below this fraction of it.
# The study's Fmax and the gradients' objective both end there.
FIRST_PEAK_DROP = 0.8

# A loading force that jitters more than this (``force_jitter``, relative to Fmax) warns: an
# unconverged contact solve leaves the records scattered about the force, and their largest,
# Fmax, sits above it by about the scatter or more (benchmarks/RESULTS.md, "the loading
# force's jitter"). Smooth runs stay below 1 %.
JITTER_WARNING = 0.02


class ForceJitterWarning(UserWarning):
    """A run's loading force jitters from record to record by more than ``JITTER_WARNING``."""


def check_window(window) -> int:
    """``window`` (records of a centred moving mean), refused unless an odd integer >= 1."""
    check_integer("window", window, 1)
    if window % 2 == 0:
        raise ValueError(f"window must be odd (a centred mean), got {window}")
    return window


def moving_mean(force: np.ndarray, window: int) -> np.ndarray:
    """``[T]`` centred moving mean of ``force [T]`` over ``window`` records (odd), over the
    records there are at the ends; 1: ``force`` itself."""
    check_window(window)
    force = np.asarray(force, dtype=float)
    if window == 1 or len(force) == 0:
        return force
    kernel = np.ones(window)
    return np.convolve(force, kernel, mode="same") / np.convolve(np.ones(len(force)), kernel, mode="same")


def force_jitter(top_displacement: np.ndarray, force: np.ndarray, peak: int) -> float:
    """The record-to-record scatter of ``force [T]`` on its way to the record ``peak``,
    relative to ``force[peak]``: the rms second difference of the records whose top
    displacement (``[T]``) lies between 0.3 and 1 times the peak's, over sqrt(6) (white noise
    of standard deviation s gives s, a smooth curve ~0). NaN with fewer than three records
    there or no positive peak."""
    x, f = np.asarray(top_displacement, dtype=float), np.asarray(force, dtype=float)
    if not len(f) or not f[peak] > 0:
        return math.nan
    before = f[(x >= 0.3 * x[peak]) & (x <= x[peak])]
    if len(before) < 3:
        return math.nan
    return float(np.sqrt(np.mean(np.diff(before, 2) ** 2) / 6) / f[peak])


def peak_index(force: np.ndarray) -> int:
    """The record of the largest finite value of ``force [T]`` (0 if none is finite)."""
    return int(np.nanargmax(force)) if np.any(np.isfinite(force)) else 0

# The time series a run records (``dynamics.scan.run_records`` returns one array per name).
RECORD_FIELDS = (
    "time", "top_displacement", "wall_normal_force", "wall_tangential_force", "broken_count",
    "kinetic_energy", "elastic_energy", "dissipated_energy", "work", "solver_iterations",
    "solver_residual", "max_penetration",
)


@dataclasses.dataclass(frozen=True)
class RunControl:
    """When a run records and when it stops: the one home of these defaults, which
    ``simulate``, ``simulate_ensemble``, the gradients, the TOML schema and the CLI read.
    Values out of range raise ``ValueError`` on construction, before any work.

    Attributes:
        max_displacement: stop once the loading wall has travelled this far (d).
        stop_after_peak: stop once bonds have broken and the loading force has fallen below
            this fraction of its peak (None: never).
        record_interval: wall travel between records (d).
        records_per_chunk: records per jitted chunk (the host checks the stop criteria
            between chunks).
        max_steps: optional cap on the number of steps.
    """

    max_displacement: float = 6e-3
    stop_after_peak: float | None = 0.3
    record_interval: float = 2e-5
    records_per_chunk: int = 20
    max_steps: int | None = None

    def __post_init__(self):
        check_real("max_displacement", self.max_displacement, low=0.0)
        check_real("stop_after_peak", self.stop_after_peak, low=0.0, high=1.0, none=True)
        check_real("record_interval", self.record_interval, low=0.0)
        check_integer("records_per_chunk", self.records_per_chunk, 1)
        check_integer("max_steps", self.max_steps, 1, none=True)


@dataclasses.dataclass
class Result:
    """One run. Units: d, m, tau (forces in k* d^2). ``T`` is the number of records.

    Attributes:
        time, top_displacement: ``[T]`` at the end of each record interval.
        wall_normal_force, wall_tangential_force: ``[T, n_walls]`` mean force of each wall
            on the grain over the interval (normal: compressive positive; tangential: magnitude).
        wall_names: the walls, in the order of the force columns.
        broken_count: ``[T, 3]`` broken bonds by mode (tension, shear t, shear s).
        kinetic_energy, elastic_energy, dissipated_energy, work: ``[T]`` (dissipated: bond
            damping + contacts + energy released by breaks; work: by the walls).
        solver_iterations: ``[T]`` mean Jacobi iterations per step; solver_residual: ``[T]``
            largest final relative impulse change; max_penetration: ``[T]`` largest predicted
            overlap at a step's end.
        fmax, delta_crit: peak of the loading wall's force (its largest record) and the top
            displacement there; ``peak(window)`` takes them from a moving mean, and
            ``force_jitter`` says how far the records scatter on the way up.
        bond_break_step, bond_break_mode: ``[n_bonds]`` (-1 while intact); a bond broke in
            step ``k`` ends at ``(k + 1) dt``, the records' time convention.
        displacement: ``[n_cells, 3]``; rotation: ``[n_cells, 3]`` rotation vectors.
        status: "max displacement", "force drop", "max steps", "interrupted" or "diverged: ...".
        The final fields (break steps and modes, displacement, rotation, ``state``, ``steps``)
        are those of the last record: the run's state freezes at the record that stops it, so
        every number, file and figure of a result describes that moment.
        steps, dt, dt_limit (the explicit stability limit; with implicit springs an accuracy
            bound, ``Scene.bond_springs``), record_every, wall_time (s, without compile),
            compile_time (s).
        scene: the scene run (wall gaps in d); zeta0: the unshifted run's delta_crit when the
            requested scene had gaps in units of zeta0 (nan otherwise).
    """

    time: np.ndarray
    top_displacement: np.ndarray
    wall_normal_force: np.ndarray
    wall_tangential_force: np.ndarray
    wall_names: tuple
    broken_count: np.ndarray
    kinetic_energy: np.ndarray
    elastic_energy: np.ndarray
    dissipated_energy: np.ndarray
    work: np.ndarray
    solver_iterations: np.ndarray
    solver_residual: np.ndarray
    max_penetration: np.ndarray
    fmax: float
    delta_crit: float
    bond_break_step: np.ndarray
    bond_break_mode: np.ndarray
    displacement: np.ndarray
    rotation: np.ndarray
    status: str
    steps: int
    dt: float
    dt_limit: float
    record_every: int
    wall_time: float
    compile_time: float
    scene: object = None
    params: object = None
    state: object = None
    zeta0: float = math.nan

    @property
    def loading_force(self) -> np.ndarray:
        """``[T]`` the normal force of the loading (first moving) wall."""
        return self.wall_normal_force[:, self.scene.loading_wall]

    @property
    def force_jitter(self) -> float:
        """The loading force's record-to-record scatter before its peak, relative to Fmax
        (``force_jitter``): ~0.3-1 % where the contact solve has converged; above
        ``JITTER_WARNING`` Fmax, the largest record, is biased up by about as much or more."""
        force = self.loading_force
        return force_jitter(self.top_displacement, force, peak_index(force))

    def peak(self, window: int = 1) -> tuple[float, float]:
        """``(Fmax, delta_crit)`` of the loading force's centred moving mean over ``window``
        records (odd; 1: the records, ``(fmax, delta_crit)``). A mean of 3 records is robust to
        an unconverged solve's jitter (``force_jitter``) and lowers a smooth peak slightly."""
        force = moving_mean(self.loading_force, window)
        at = peak_index(force)
        return float(force[at]), float(self.top_displacement[at])


def rotation_vector(quat: np.ndarray) -> np.ndarray:
    """``[n, 3]`` axis * angle of unit quaternions ``[n, 4]``."""
    w, e = quat[:, 0], quat[:, 1:]
    s = np.linalg.norm(e, axis=1)
    angle = 2 * np.arctan2(s, w)
    scale = np.where(s > 0, angle / np.where(s > 0, s, 1.0), 2.0)
    return e * scale[:, None]
