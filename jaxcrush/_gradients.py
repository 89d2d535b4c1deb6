"""Derivatives of Fmax with respect to the physical parameters (forward and reverse mode).

The objective is a smooth maximum of the loading wall's recorded force over a fixed number
of records ``T`` (found by a plain run to the force drop):
``Fmax_s = m + tau log sum_t exp((F_t - m) / tau)``, ``m = max F`` (held constant: it only
shifts the sum), ``tau = temperature x m``; ``Fmax_s -> max F`` as the temperature goes to 0
(``Fmax <= Fmax_s <= Fmax + tau log T``).

Brittle breakage is a step in the strengths: plain differentiation of the brittle model sees
the strengths only through comparisons and returns 0 for them (and misses the shift of the
break events for every other parameter). Use ``Scene(bond_breakage="smooth")``, whose damage
ramp of width ``Params.break_width`` makes every quantity differentiable; its results and
derivatives approach the brittle ones as the width shrinks (``tests/test_gradients.py``). In a
brittle scene the derivatives returned are those of the trajectory with the break events held
at the steps where they happened: exact for the stiffnesses, damping and friction until the
first break, and 0 for the strengths.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ._params import Params
from ._records import run_records
from ._simulate import cast_params, check_loading, prepare, simulate, steps_per_record
from ._state import initial_state

__all__ = ["fmax_and_grad", "smooth_max", "Sensitivity"]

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


def smooth_max(force, temperature: float):
    """``m + tau log sum exp((F - m) / tau)`` of ``force [T]``, ``tau = temperature x m``."""
    m = jax.lax.stop_gradient(jnp.max(force))
    tau = temperature * m
    return m + tau * jnp.log(jnp.sum(jnp.exp((force - m) / tau)))


def fmax_and_grad(tessellation, scene, params=None, wrt=("sigma_n", "k_n", "mu_walls"), mode: str = "forward",
                  per_bond=(), temperature: float = 0.01, n_records: int | None = None,
                  record_interval: float = 2e-5, **simulate_kwargs) -> Sensitivity:
    """The smooth Fmax of one run and its derivatives with respect to ``wrt`` (Params fields).

    Args:
        mode: ``"forward"`` (one tangent per parameter, carried with the run: cheap for a
            few scalars) or ``"reverse"`` (one backward pass for every parameter and bond,
            with checkpointed records and steps, memory ~ sqrt(steps)).
        per_bond: fields of ``wrt`` (among k_n, k_t, sigma_n, sigma_t, damping) whose
            derivative is wanted per bond, ``[n_bonds]`` (reverse mode only).
        temperature: of the smooth maximum, relative to Fmax.
        n_records: records in the differentiated run (default: those of a plain run to the
            force drop, ``simulate`` with ``simulate_kwargs``).
    """
    params = Params.for_case(scene.case) if params is None else params
    wrt, per_bond = tuple(wrt), tuple(per_bond)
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
    if not (np.isfinite(temperature) and temperature > 0):
        raise ValueError(f"temperature must be a finite number > 0, got {temperature!r}")
    loading = check_loading(scene)
    if n_records is None:
        plain = simulate(tessellation, scene, params, record_interval=record_interval, progress=False,
                         **simulate_kwargs)
        n_records = len(plain.time)
    if not (isinstance(n_records, int) and n_records >= 1):
        raise ValueError(f"n_records must be an integer >= 1, got {n_records!r}")
    model, params, info = prepare(tessellation, scene, params)
    record_every = steps_per_record(record_interval, float(params.velocity), info["dt"])
    dtype = jnp.dtype(scene.dtype)
    state = initial_state(model, scene)
    n_bonds = model.n_bonds
    base = cast_params(params.replace(**{k: jnp.broadcast_to(jnp.asarray(getattr(params, k), dtype), (n_bonds,))
                                         for k in per_bond}), dtype)
    remat = mode == "reverse"

    def objective(p):
        force = run_records(scene, model, p, state, n_records, record_every, remat)[1]["wall_normal_force"]
        force = force[:, loading]
        return smooth_max(force, temperature), jnp.max(force)

    if mode == "forward":
        zero = jax.tree_util.tree_map(jnp.zeros_like, base)
        tangents = [zero.replace(**{k: jnp.ones_like(getattr(base, k))}) for k in wrt]
        stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *tangents)
        jvp = jax.jit(jax.vmap(lambda t: jax.jvp(objective, (base,), (t,)), out_axes=((None, None), (0, 0))))
        (value, hard), (slopes, _) = jvp(stacked)
        grad = {k: float(v) for k, v in zip(wrt, np.asarray(slopes))}
    else:
        (value, hard), g = jax.jit(jax.value_and_grad(objective, has_aux=True))(base)
        grad = {k: (np.asarray(getattr(g, k), float) if k in per_bond else float(np.sum(getattr(g, k))))
                for k in wrt}
    return Sensitivity(fmax=float(value), fmax_hard=float(hard), grad=grad, n_records=n_records,
                       record_every=record_every, dt=info["dt"])
