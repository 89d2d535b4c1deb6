"""Derivatives of Fmax with respect to the physical parameters (forward and reverse mode).

The objective is a smooth maximum of the loading wall's recorded force over a fixed number
of records ``T`` (by default those of a plain run to the force drop):
``Fmax_s = m + tau log sum_t exp((F_t - m) / tau)``, ``m = max F`` (held constant: it only
shifts the sum), ``tau = temperature x max F`` (differentiated); ``Fmax_s -> max F`` as the temperature goes to 0
(``Fmax <= Fmax_s <= Fmax + tau log T``). The time step, the record interval and the
solver's step size are held fixed (they are numerical choices, not physics): the derivatives
are those of the discrete model at that dt, and a finite difference must hold them fixed too
(``FmaxObjective`` does).

Two things make the discrete model non-differentiable, and the smoothed model removes both:

* Brittle breakage is a step in the strengths: plain differentiation of the brittle model
  sees the strengths only through comparisons and returns 0 for them (and misses the shift of
  the break events for every other parameter). ``Scene(bond_breakage="smooth")`` replaces the
  step by a damage ramp of width ``Params.break_width``; its results and derivatives approach
  the brittle ones as the width shrinks (``tests/test_gradients.py``). In a brittle scene the
  derivatives returned are those of the trajectory with the break events held at the steps
  where they happened: exact for the stiffnesses, damping and friction until the first break,
  and 0 for the strengths.
* Rigid contacts on every face (all touching at gap 0 from the start) make the discrete
  dynamics chaotic: the tangent of the wall force grows geometrically per record before any
  bond is damaged, and a change in the last bit of the rounding (a vmapped instead of a plain
  program) moves the force by percents by the peak; AD and finite differences of such a map
  agree at no step size. Compliant contacts
  (``Scene(contact_stiffness=kappa)``) make the contact problem strongly monotone and the
  dynamics regular: with kappa = 100 the per-record AD tangents equal central differences
  through the peak and after it (``tests/test_gradients.py``). ``fmax_and_grad`` warns for
  a scene with rigid contacts. The compliance lowers Fmax, more the softer it is (README,
  "Derivatives of Fmax").

Through each contact solve the derivative is, by default, that of its iterations as run
(``Solver(derivative="unrolled")``: exact for the discrete model, converged or not). The
option ``Solver(derivative="implicit")`` differentiates the contact problem's solution
instead (the linearised problem at the last iterate, ``dynamics.solver``): the same values, cheaper
derivatives (the iterations are neither recorded nor recomputed for the reverse pass), exact
for converged solves and off by as much as the solves are from converged otherwise
(``tests/test_gradients.py``).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._params import Params, stack_params
from .._scene import Scene
from .._result import FIRST_PEAK_DROP, RunControl
from ..dynamics.scan import run_records
from ..dynamics.state import initial_state
from ..model.build import stack_models, to_device
from ..model.prepare import (DT_SAFETY, cast_params, check_dt_safety, check_loading, choose_dt, host_model,
                             steps_per_record, with_time_step)
from ..grain.tessellation import Tessellation
from .ensemble import Member, batch_key, simulate_ensemble

__all__ = ["FmaxObjective", "Sensitivity", "EnsembleSensitivity", "fmax_and_grad", "ensemble_fmax_and_grad",
           "forward_program", "reverse_program", "smooth_max", "TEMPERATURE"]

TEMPERATURE = 0.01  # of the smooth maximum, relative to Fmax

_FIELDS = tuple(f.name for f in dataclasses.fields(Params))
_PER_BOND = ("k_n", "k_t", "sigma_n", "sigma_t", "damping")


@dataclasses.dataclass
class Sensitivity:
    """``fmax``: the smooth maximum (the objective); ``fmax_hard``: the plain maximum of the
    same records; ``grad``: {parameter: dFmax_s/dp} (a float, or ``[n_bonds]`` for the
    per-bond maps); ``n_records``, ``record_every``, ``dt``."""

    fmax: float
    fmax_hard: float
    grad: dict
    n_records: int
    record_every: int
    dt: float


@dataclasses.dataclass
class EnsembleSensitivity:
    """``members``: one ``Sensitivity`` per member (in order); ``fmax``: the mean smooth
    Fmax; ``grad``: the mean over the members of the scalar derivatives (the per-bond maps
    belong to each member's tessellation and are only in ``members``)."""

    members: list
    fmax: float
    grad: dict


def smooth_max(force, temperature: float):
    """``m + tau log sum exp((F - m) / tau)`` of ``force [T]``, ``tau = temperature x m``."""
    tau = temperature * jnp.max(force)
    # The shift only keeps exp in range (the value does not depend on it): hold it constant.
    m = jax.lax.stop_gradient(jnp.max(force))
    return m + tau * jnp.log(jnp.sum(jnp.exp((force - m) / tau)))


class FmaxObjective:
    """The smooth Fmax of a batch of members as a function of their ``Params``, with the
    models, the time step, the record interval and the number of records fixed.

    Args:
        members: ``Member``s whose scenes share one compiled step (``batch_key``).
        dt: the time step of every member (default ``dt_safety`` x the smallest stability
            limit of the members at their own params).
        n_records: records of every run (default: the most any member needs in a plain run
            (``simulate_ensemble``) to its first force drop, ``stop_after_peak``).
        stop_after_peak: the first force drop ends the plain run once the force has fallen
            below this fraction of its peak (default ``FIRST_PEAK_DROP``: the first crack; after it the
            fragments' dynamics is irregular, its derivatives follow no smooth trend).
        per_bond: Params fields carried per bond, ``[M, bonds]`` (for per-bond derivatives).
        remat: checkpoint records and steps (for reverse mode).

    Attributes: ``params`` (the members' Params stacked on a leading axis ``[M]``, the
    per-bond fields ``[M, bonds]``, bonds padded to a common capacity), ``n_records``,
    ``record_every``, ``dt``, ``n_bonds`` (per member), ``runs`` (the members' plain runs
    that set ``n_records``, or None when it was given).
    """

    def __init__(self, members, *, dt=None, dt_safety: float = DT_SAFETY, n_records: int | None = None,
                 stop_after_peak: float = FIRST_PEAK_DROP, record_interval: float = RunControl.record_interval, temperature: float = TEMPERATURE,
                 per_bond=(), remat: bool = False):
        members = list(members)
        if not members:
            raise ValueError("no members")
        if not (np.isfinite(temperature) and temperature > 0):
            raise ValueError(f"temperature must be a finite number > 0, got {temperature!r}")
        scene = batch_key(members[0].scene)
        for i, m in enumerate(members):
            if batch_key(m.scene) != scene:
                raise ValueError(f"member {i} ({m.label or 'no label'}): its scene compiles another step than "
                                 "member 0's (only wall geometry may differ); differentiate such groups apart")
        check_dt_safety(dt_safety)
        built = []
        for i, m in enumerate(members):
            try:
                built.append(host_model(m.tessellation, m.scene, m.params))
                if dt is not None:
                    choose_dt(dt, dt_safety, built[-1][2])
            except ValueError as err:
                raise ValueError(f"member {i} ({m.label or 'no label'}): {err}") from None
        if dt is None:
            dt = dt_safety * min(info["dt_limit"] for _, _, info in built)
        hosts = [with_time_step(h, m.scene, p, info, dt)[0] for (h, p, info), m in zip(built, members)]
        params = [p for _, p, _ in built]
        members = [dataclasses.replace(m, params=p) for m, p in zip(members, params)]
        self.runs = None
        if n_records is None:
            self.runs = simulate_ensemble(members, dt=dt, record_interval=record_interval,
                                          stop_after_peak=stop_after_peak, progress=False)
            n_records = max(len(r.time) for r in self.runs)
        if not (isinstance(n_records, int) and n_records >= 1):
            raise ValueError(f"n_records must be an integer >= 1, got {n_records!r}")
        dtype = jnp.dtype(scene.dtype)
        # The differentiated program solves by the XLA iterations (Solver.kernel "xla"): derivatives
        # pass through them whatever the kernel (dynamics.solver), and the fused kernel's batching
        # cannot follow a vmap over tangents around the vmap over members (it fails to trace).
        scene = scene.replace(solver=dataclasses.replace(scene.solver, kernel="xla"))
        self.scene, self.dt, self.n_records, self.temperature = scene, float(dt), n_records, temperature
        self.record_every = steps_per_record(record_interval, max(float(np.max(p.velocity)) for p in params), dt)
        self.n_bonds = [m.tessellation.n_faces for m in members]
        self.model = to_device(stack_models(hosts), dtype)
        self.loading = jnp.asarray([check_loading(m.scene) for m in members])
        self.state = jax.vmap(lambda m: initial_state(m, scene))(self.model)
        self.per_bond = tuple(per_bond)
        self.params = self.stack(params)
        self.remat = remat
        self._values = jax.jit(self._evaluate)

    def stack(self, params):
        """A list of one ``Params`` per member as the stacked, cast Params this evaluates."""
        capacity = self.model.bond_length.shape[1]
        params = [p.replace(**{k: np.broadcast_to(np.asarray(getattr(p, k), float), (n,)) for k in self.per_bond})
                  for p, n in zip(params, self.n_bonds)]
        return cast_params(stack_params(params, self.n_bonds, capacity), jnp.dtype(self.scene.dtype))

    def _evaluate(self, params):
        def one(model, p, state, loading):
            force = run_records(self.scene, model, p, state, self.n_records, self.record_every, self.remat)[1]
            force = force["wall_normal_force"][:, loading]
            return smooth_max(force, self.temperature), jnp.max(force)

        return jax.vmap(one)(self.model, params, self.state, self.loading)

    def __call__(self, params):
        """``(Fmax_s [M], Fmax [M])`` at stacked ``params`` (traceable: differentiate it)."""
        return self._values(params)

    def at(self, params) -> np.ndarray:
        """``Fmax_s [M]`` for a list of one ``Params`` per member."""
        return np.asarray(self._values(self.stack(params))[0])


def _check_request(wrt, mode, per_bond):
    for name in wrt:
        if name not in _FIELDS:
            raise ValueError(f"wrt: {name!r} is not a Params field; fields: {list(_FIELDS)}")
    if mode not in ("forward", "reverse"):
        raise ValueError(f"mode must be 'forward' or 'reverse', got {mode!r}")
    for name in per_bond:
        if name not in wrt or name not in _PER_BOND:
            raise ValueError(f"per_bond: {name!r} must be in wrt and one of {_PER_BOND}")
    if per_bond and mode != "reverse":
        raise ValueError("per-bond derivatives need mode='reverse' (one tangent per bond in forward mode)")


def forward_program(objective: FmaxObjective, wrt):
    """``f(params) -> ((Fmax_s [M], Fmax [M]), (dFmax_s/dp [len(wrt), M], ...))``: one
    tangent per field of ``wrt``, vmapped, carried with one forward run."""
    def run(base):
        zero = jax.tree_util.tree_map(jnp.zeros_like, base)
        tangents = [zero.replace(**{k: jnp.ones_like(getattr(base, k))}) for k in wrt]
        stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *tangents)
        # The members are independent: a tangent of ones on every member gives each its own slope.
        return jax.vmap(lambda t: jax.jvp(objective, (base,), (t,)), out_axes=((None, None), (0, 0)))(stacked)

    return run


def reverse_program(objective: FmaxObjective):
    """``f(params) -> ((sum Fmax_s, (Fmax_s [M], Fmax [M])), dFmax_s/dparams)``: one backward
    pass (checkpointed if the objective was built with ``remat``)."""
    def total(p):
        value, hard = objective(p)
        # The members are independent: the gradient of the sum is each one's own.
        return jnp.sum(value), (value, hard)

    return jax.value_and_grad(total, has_aux=True)


def ensemble_fmax_and_grad(members: Sequence[Member], wrt: Sequence[str] = ("sigma_n", "k_n", "mu_walls"),
                           mode: str = "forward", per_bond: Sequence[str] = (),
                           temperature: float = TEMPERATURE, n_records: int | None = None, stop_after_peak: float = FIRST_PEAK_DROP,
                           dt: float | None = None, record_interval: float = RunControl.record_interval
                           ) -> EnsembleSensitivity:
    """The smooth Fmax of every member and its derivatives with respect to ``wrt`` (Params
    fields), vmapped over the members (padded to common capacities), and their means.

    Args:
        members: ``Member``s sharing one compiled step (replicate tessellations, contact
            angles, params).
        mode: ``"forward"`` (one tangent per parameter, carried with the run: cheap for a
            few scalars) or ``"reverse"`` (one backward pass for every parameter and bond,
            with checkpointed records and steps: memory ~ sqrt(steps)).
        per_bond: fields of ``wrt`` (among k_n, k_t, sigma_n, sigma_t, damping) whose
            derivative is wanted per bond, ``[n_bonds]`` (reverse mode only).
        temperature: of the smooth maximum, relative to Fmax.
        n_records, stop_after_peak, dt, record_interval: as in ``FmaxObjective``.
    """
    wrt, per_bond = tuple(wrt), tuple(per_bond)
    _check_request(wrt, mode, per_bond)
    members = list(members)
    for m in members:
        if m.scene.contact_stiffness is None:
            warnings.warn("rigid contacts (Scene.contact_stiffness=None): the discrete dynamics is chaotic and its "
                          "derivatives grow without bound with the run length; use compliant contacts "
                          "(e.g. contact_stiffness=100) for meaningful derivatives (jaxcrush.run.gradients)",
                          stacklevel=3)
            break
    objective = FmaxObjective(members, dt=dt, n_records=n_records, stop_after_peak=stop_after_peak,
                              record_interval=record_interval,
                              temperature=temperature, per_bond=per_bond, remat=mode == "reverse")
    base = objective.params
    if mode == "forward":
        (value, hard), (slopes, _) = jax.jit(forward_program(objective, wrt))(base)
        slopes = np.asarray(slopes)
        grads = [{k: float(slopes[i, j]) for i, k in enumerate(wrt)} for j in range(len(members))]
    else:
        (_, (value, hard)), g = jax.jit(reverse_program(objective))(base)
        grads = []
        for j, n in enumerate(objective.n_bonds):
            def member_grad(k, j=j, n=n):
                a = np.asarray(getattr(g, k)[j], float)
                return a[:n] if k in per_bond else float(np.sum(a))

            grads.append({k: member_grad(k) for k in wrt})
    value, hard = np.asarray(value), np.asarray(hard)
    sens = [Sensitivity(fmax=float(value[j]), fmax_hard=float(hard[j]), grad=grads[j],
                        n_records=objective.n_records, record_every=objective.record_every, dt=objective.dt)
            for j in range(len(members))]
    mean = {k: float(np.mean([s.grad[k] if np.ndim(s.grad[k]) == 0 else np.sum(s.grad[k]) for s in sens]))
            for k in wrt}
    return EnsembleSensitivity(members=sens, fmax=float(np.mean(value)), grad=mean)


def fmax_and_grad(tessellation: Tessellation, scene: Scene, params: Params | None = None,
                  wrt: Sequence[str] = ("sigma_n", "k_n", "mu_walls"), mode: str = "forward",
                  per_bond: Sequence[str] = (), temperature: float = TEMPERATURE, n_records: int | None = None,
                  stop_after_peak: float = FIRST_PEAK_DROP, dt: float | None = None,
                  record_interval: float = RunControl.record_interval) -> Sensitivity:
    """The smooth Fmax of one run and its derivatives with respect to ``wrt`` (Params fields):
    ``ensemble_fmax_and_grad`` of one member (see it for the arguments)."""
    member = Member(tessellation, scene, params)
    return ensemble_fmax_and_grad([member], wrt=wrt, mode=mode, per_bond=per_bond, temperature=temperature,
                                  n_records=n_records, stop_after_peak=stop_after_peak, dt=dt,
                                  record_interval=record_interval).members[0]
