"""Projected Jacobi for the frictional contact problem of one Moreau-Jean step (device side).

Unknowns: the impulses P at every contact point. With u = u_free + W P (W = H^T M^-1 H, the
Delassus operator), Signorini's condition and Coulomb's law in De Saxce's form hold on
``u~_n = u_n + b``:

    u~_n >= 0,  P_n >= 0,  P_n u~_n = 0,  P in K_mu,
    -(u~_n + mu |u_t|, u_t) in the normal cone of K_mu at P,

with two choices of the law (``Scene.contact_law``), and, for compliant contacts
(``Scene.contact_stiffness``), ``u~_n = u_n + b + c P_n`` with the compliance
``c = beta / (theta dt^2 K)``: at rest on an overlap g < 0 the impulse is then that of a
spring of stiffness K, ``P_n = -dt K g``, solved implicitly in the same iteration (c -> 0
recovers the rigid contact);

* ``"gap"`` (default): ``b = (max(g, 0) + beta min(g, 0)) / (theta dt)``, g the gap where
  the problem is posed: an open point may close exactly by the end of the step, and an
  overlap left by the previous step is removed at the rate ``beta`` per step
  (``Scene.contact_correction``; beta = 1 removes it at once, which makes the forces of an
  unconverged solve jump from step to step). No drift. Impacts are inelastic for theta = 1;
  for theta < 1 they rebound with restitution (1 - theta) / theta.
* ``"velocity"``: Moreau's velocity-level law: ``b = 0`` on the points whose gap, predicted
  from the free motion, closes (``g + theta dt u_free_n <= 0``), the others carry nothing.
  Inelastic for every theta, but overlaps left by an unconverged solve are never corrected.

Jacobi (``Solver.method = "jacobi"``): every point at once, ``P <- proj_K(P - rho u~)`` with ``rho = omega / W_nn`` (W_nn
the point's effective inverse mass along its normal times its multiplicity, the points that
share its cells' contact: the face's points, the cell's points on the wall or, with
``Solver(wall_multiplicity="closing")``, those of them that can close within the step
(``closing_wall_points``, ``_closing_wall_steps``); omega = relaxation / lambda_max(D^-1 W)), then the velocities from
the new impulses. The loop has a fixed length (``max_iter``); with
``tol > 0`` it freezes once the relative impulse change falls below ``tol`` (it still vmaps
and differentiates), with ``tol = 0`` it computes no stopping test at all. The iteration
count and the last relative impulse change are returned. APGD and Chebyshev accelerate it
(see ``_method``).

The iterations run as the XLA program of this module or, on the CPU, as one fused kernel
(``Solver.kernel``, ``dynamics.kernel``) that computes the same iterates to round-off; the
kernel gives values only, derivatives always pass through this module's iterations. With
``Solver(coefficients="float32")`` both solve the problem whose rows' coefficients are rounded
to float32 (``_rounded``), in the scene's dtype otherwise.

Derivatives (``Solver.derivative``): ``"unrolled"`` differentiates the iterations;
``"implicit"`` (``_implicit``) the solution P of the fixed-point equation P = J(P, theta) of
the projected Jacobi map J, whatever method found it: ``dP = J_P dP + J_theta dtheta``, with
the Jacobians at the last iterate, iterated by the same method from the warm start's tangent.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name
import numpy as np

import dataclasses
import functools
import warnings

from . import kernel, vec
from .contacts import impulses_to_cells, relative_velocities

__all__ = ["contact_problem", "solve_contacts", "SOLUTION_NAME"]

# The ``checkpoint_name`` of a solve's impulses with the implicit derivative.
SOLUTION_NAME = "contact_solution"

# ``Solver(wall_multiplicity="closing")``: a wall point counts among its cell's closing points
# when its gap is at most this many times the distance it can close in one step. A point left
# out that closes after all only steps shorter (the "all" step), so the margin is generous.
CLOSING_MARGIN = 5.0


def _norm2(a, b):
    s = a * a + b * b
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0), pos


def _cone(xn, xt, xs, mu):
    """Projection onto ``{|P_t| <= mu P_n}`` of components given apart (a stacked [..., 3]
    array's strided components cost XLA:CPU twice the arithmetic)."""
    nt, pos = _norm2(xt, xs)
    inside = nt <= mu * xn
    polar = mu * nt <= -xn
    side = (xn + mu * nt) / (1.0 + mu * mu)
    scale = jnp.where(pos, mu * side / jnp.where(pos, nt, 1.0), 0.0)
    scale = jnp.where(inside, 1.0, jnp.where(polar, 0.0, scale))
    return jnp.where(inside, xn, jnp.where(polar, 0.0, side)), scale * xt, scale * xs


def _local_update(impulse, u, bias, active, rho, mu, frictional, compliance=None):
    """One projected step for ``impulse`` and ``u`` ``[m, ...]`` (component-major)."""
    un = u[0] + bias
    if compliance is not None:
        un = un + compliance * impulse[0]
    if frictional:
        slip, _ = _norm2(u[1], u[2])
        parts = _cone(impulse[0] - rho * (un + mu * slip), impulse[1] - rho * u[1], impulse[2] - rho * u[2], mu)
        return jnp.stack([jnp.where(active, c, 0.0) for c in parts])
    return jnp.where(active, jnp.maximum(impulse[0] - rho * un, 0.0), 0.0)[None]


def _dashpot_update(impulse, u, rows):
    new = impulse - rows.rho * u - rows.decay * impulse
    return jnp.where(rows.mask, new, 0.0)


def _velocities(data, impulses):
    """``[n, 6]`` end-of-step (v, w) of the cells under ``impulses``."""
    imp = impulses_to_cells(data["model"], data["contacts"], impulses)
    dw = vec.join(vec.matvec(data["inv_inertia"], imp[:, 3:]))
    return data["v6_free"] + jnp.concatenate([imp[:, :3] * data["inv_mass"], dw], axis=1)


def _project_step(scene, data, impulses):
    """The projected Jacobi map: every point's projected step from the velocities of
    ``impulses``; its fixed points solve the contact problem."""
    contacts = data["contacts"]
    # Materialised: left to XLA, the relative velocities (gathers and frame products) are
    # fused into each of their consumers in the update and recomputed there, several times
    # per iteration (benchmarks/RESULTS.md, "Cost of a solver iteration").
    u = jax.lax.optimization_barrier(relative_velocities(data["model"], contacts, _velocities(data, impulses)))
    new = (
        _local_update(impulses[0], u[0], data["face_bias"], data["face_active"], contacts.face_rho, data["mu_cells"],
                      scene.cell_friction, contacts.face_compliance),
        _local_update(impulses[1], u[1], data["wall_bias"], data["wall_active"], contacts.wall_rho, data["mu_walls"],
                      scene.wall_friction),
    )
    if contacts.dashpots is not None:
        new = new + (_dashpot_update(impulses[2], u[2], contacts.dashpots),)
    return new


def _method(scene, data, apply, start, primal=True):
    """``(advance, state)`` of the solver's method iterating the map ``apply`` (impulses ->
    impulses) from ``start``. ``primal=False`` iterates a linear (affine) map, a tangent: no
    projection of the extrapolated iterates and no restart (both depend on the iterates'
    values, so they are not linear in them)."""
    solver = scene.solver
    if solver.method == "jacobi":
        def advance(state):
            return {"p": apply(state["p"])}

        return advance, {"p": start}
    one = jnp.ones((), data["v6_free"].dtype)
    if solver.method == "chebyshev":
        # Chebyshev semi-iteration on the projected Jacobi map J: P_k+1 = proj(omega_k+1
        # (J(P_k) - P_k-1) + P_k-1), omega = 1 for the first ``delay`` iterations, then the
        # Chebyshev weights of spectral radius rho (Wang 2015). The projection keeps the
        # extrapolated impulses admissible (the face and wall rows; dashpot rows are free).
        rho2 = solver.spectral_radius**2
        mus = (data["mu_cells"], data["mu_walls"])
        frictional = (scene.cell_friction, scene.wall_friction)

        def admissible(x, j):
            if j >= 2 or not primal:
                return x
            if frictional[j]:
                return jnp.stack(_cone(x[0], x[1], x[2], mus[j]))
            return jnp.maximum(x, 0.0)

        def advance(state):
            k, omega = state["k"], state["omega"]
            omega = jnp.where(k < solver.delay, 1.0,
                              jnp.where(k == solver.delay, 2.0 / (2.0 - rho2), 4.0 / (4.0 - rho2 * omega)))
            jac = apply(state["p"])
            new = tuple(admissible(omega * (a - b) + b, j) for j, (a, b) in enumerate(zip(jac, state["last"])))
            return {"p": new, "last": state["p"], "k": k + 1, "omega": omega}

        return advance, {"p": start, "last": start, "k": jnp.zeros((), jnp.int32), "omega": one}

    # Nesterov-accelerated projected gradient with gradient restart (O'Donoghue and
    # Candes): the step from the extrapolated point y, momentum dropped where the step turns
    # against the last move: per point (``Solver.restart = "point"``, no reduction per
    # iteration, which on XLA:CPU can cost as much as the iteration itself) or, "global",
    # everywhere at once with the momentum's sequence t started again.
    global_restart = solver.restart == "global" and primal

    def advance(state):
        t = state["t"]
        new = apply(state["y"])
        t_next = 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * t * t))
        beta = (t - 1.0) / t_next
        if global_restart:
            turn = sum(jnp.sum((y - n) * (n - p)) for n, p, y in zip(new, state["p"], state["y"])) > 0
            beta, t_next = jnp.where(turn, 0.0, beta), jnp.where(turn, 1.0, t_next)

        def extrapolate(n, p, y):
            if not primal or global_restart:
                return n + beta * (n - p)
            turn = vec.sum_axis((y - n) * (n - p), axis=0) > 0
            return n + jnp.where(turn, 0.0, beta) * (n - p)

        y = tuple(extrapolate(n, p, y) for n, p, y in zip(new, state["p"], state["y"]))
        return {"p": new, "y": y, "t": t_next}

    return advance, {"p": start, "y": start, "t": one}


def _iterate(scene, data, start, remat):
    """``(impulses, iterations, residual)`` of the solver's iterations from ``start``."""
    advance, state = _method(scene, data, lambda p: _project_step(scene, data, p), start)
    if remat:
        # The reverse pass recomputes each iteration from its start instead of storing its
        # intermediates, which on XLA:CPU costs more than the recomputation (benchmarks/
        # RESULTS.md). Not in forward mode: the checkpoint's barrier slows its tangents.
        advance = jax.checkpoint(advance)
    tiny = jnp.finfo(data["v6_free"].dtype).tiny

    def residual(new, old):
        change = sum(jnp.sum((n - p) ** 2) for n, p in zip(new["p"], old["p"]))
        size = sum(jnp.sum(n**2) for n in new["p"])
        return jnp.sqrt(change / (size + tiny))

    tol = scene.solver.tol
    if tol > 0:
        # Freeze once converged: the loop keeps its fixed length (vmap, reverse mode).
        def body(_, carry):
            state, done, iters, res = carry
            new = advance(state)
            res = jnp.where(done, res, residual(new, state))
            state = jax.tree_util.tree_map(lambda a, b: jnp.where(done, b, a), new, state)
            return state, done | (res <= tol), iters + jnp.where(done, 0, 1), res

        carry = (state, jnp.zeros((), bool), jnp.zeros((), jnp.int32), jnp.zeros((), data["v6_free"].dtype))
        state, _, iters, res = jax.lax.fori_loop(0, scene.solver.max_iter, body, carry)
        return state["p"], iters, res
    # A fixed number of iterations: no per-iteration reductions for a stopping test, and the
    # last iteration apart, so that the loop does not carry (and copy) the previous iterate
    # only for the residual.
    state = jax.lax.fori_loop(0, scene.solver.max_iter - 1, lambda _, st: advance(st), state)
    new = advance(state)
    return new["p"], jnp.asarray(scene.solver.max_iter, jnp.int32), residual(new, state)


@functools.lru_cache(maxsize=None)
def _warn_unbuilt(why):
    warnings.warn(f"the fused contact kernel is not available ({why}); the solve runs as the XLA program "
                  "(Solver(kernel='xla') silences this)", RuntimeWarning, stacklevel=4)


def _uses_kernel(scene, contacts) -> bool:
    """Whether the CPU runs this solve by the fused kernel (``Solver.kernel``); raises where
    ``kernel="native"`` cannot."""
    choice = scene.solver.kernel
    if choice == "xla":
        return False
    ok, why = kernel.available(scene, contacts)
    if not ok and choice == "native":
        raise kernel.KernelUnavailable(f"Solver(kernel='native') cannot run this solve: {why}")
    if not ok and kernel.unsupported(scene) is None:
        _warn_unbuilt(why)
    return ok


def _values(scene, data, start):
    """``(impulses, iterations, residual)`` of the solve without derivatives: by the fused
    kernel where the scene uses it and the program runs on the CPU, else by ``_iterate``."""
    if not _uses_kernel(scene, data["contacts"]):
        return _iterate(scene, data, start, False)
    return jax.lax.platform_dependent(data, start, cpu=lambda d, s: kernel.solve(scene, d, s, _velocities),
                                      default=lambda d, s: _iterate(scene, d, s, False))


def _unrolled(scene, remat):
    """``_iterate`` with the unrolled derivative, its values by ``_values``: the tangents (and
    a reverse pass) differentiate the XLA iterations, which give the same values."""
    @jax.custom_jvp
    def solve(data, start):
        return _values(scene, data, start)

    @solve.defjvp
    def solve_jvp(primals, tangents):
        return jax.jvp(lambda d, s: _iterate(scene, d, s, remat), primals, tangents)

    return solve


def _implicit(scene):
    """``_iterate`` with the derivative ``Solver(derivative="implicit")``: the tangent of the
    impulses solves the linearised fixed-point equation at the solve's last iterate P,
    ``dP = J_P dP + J_theta dtheta`` (J the projected Jacobi map's Jacobians there), iterated
    by the same method for ``max_iter`` iterations from the warm start's tangent. It is the
    implicit-function derivative of the contact problem when the solve has converged; the
    unrolled derivative instead differentiates every iteration (exact for the iterations
    as run, converged or not). What it saves: the solver's iterations are not recorded or
    recomputed for the reverse pass, and neither mode carries the contact rows' tangents
    (or cotangents) through the iterations, only once per step."""
    @jax.custom_jvp
    def solve(data, start):
        return _values(scene, data, start)

    @solve.defjvp
    def solve_jvp(primals, tangents):
        data, start = primals
        d_data, d_start = tangents
        impulses, iters, res = _values(scene, data, start)
        # Named so that a checkpointed step can keep the solution: its backward pass then
        # reruns the step without the iterations (the tangent below needs only P).
        impulses = tuple(checkpoint_name(i, SOLUTION_NAME) for i in impulses)
        rhs = jax.jvp(lambda d: _project_step(scene, d, impulses), (data,), (d_data,))[1]
        lin = jax.linearize(lambda p: _project_step(scene, data, p), impulses)[1]
        advance, state = _method(scene, data, lambda x: tuple(a + b for a, b in zip(lin(x), rhs)), d_start,
                                 primal=False)
        tangent = jax.lax.fori_loop(0, scene.solver.max_iter, lambda _, st: advance(st), state)["p"]
        return (impulses, iters, res), (tangent, np.zeros((), jax.dtypes.float0), jnp.zeros_like(res))

    return solve


def _rounded(data):
    """``data`` with the rows' coefficients rounded to float32 and kept in their dtype
    (``Solver(coefficients="float32")``): what every kernel then solves (the fused kernel
    stores them in float32 exactly)."""
    def r(x):
        if not hasattr(x, "dtype"):  # a Python number (the velocity law's zero bias) is exact
            return x
        return x.astype(jnp.float32).astype(x.dtype)

    c = data["contacts"]
    contacts = dataclasses.replace(
        c, face_frame=jax.tree_util.tree_map(r, c.face_frame), face_ang=jax.tree_util.tree_map(r, c.face_ang),
        face_rho=r(c.face_rho), wall_frame=jax.tree_util.tree_map(r, c.wall_frame),
        wall_ang=jax.tree_util.tree_map(r, c.wall_ang), wall_speed=r(c.wall_speed), wall_rho=r(c.wall_rho),
        face_compliance=None if c.face_compliance is None else r(c.face_compliance),
        dashpots=None if c.dashpots is None else dataclasses.replace(
            c.dashpots, frame=jax.tree_util.tree_map(r, c.dashpots.frame),
            ang=jax.tree_util.tree_map(r, c.dashpots.ang), rho=r(c.dashpots.rho), decay=r(c.dashpots.decay)))
    return dict(data, contacts=contacts, **{k: r(data[k]) for k in ("face_bias", "wall_bias", "mu_cells", "mu_walls")})


def closing_wall_points(model, contacts, params, v6_free, theta_dt):
    """``[w]`` the wall points that can close within the step: gap at most ``CLOSING_MARGIN``
    theta dt times the larger of the loading speed and the point's approach speed under the
    free velocities ``v6_free [n, 6]``."""
    vc = v6_free[model.wall_cell].T  # [6, w]
    rows = (contacts.wall_frame[0], contacts.wall_ang[0])
    approach = contacts.wall_speed - sum(rows[0][i] * vc[i] + rows[1][i] * vc[3 + i] for i in range(3))
    reach = CLOSING_MARGIN * theta_dt * jnp.maximum(params.velocity, approach)
    return (contacts.wall_gap <= reach) & contacts.wall_mask


def _closing_wall_steps(model, contacts, params, scene, v6_free, inv_inertia, theta_dt):
    """``contacts`` with the wall rows' steps of ``Solver(wall_multiplicity="closing")``: each
    point's step divided by the number of its cell's points on its wall that can close within
    the step (``closing_wall_points``) instead of all of them, and, with wall friction, by the
    ratio of its largest row diagonal to the normal one (its three rows share one step)."""
    cell = model.wall_cell
    closing = closing_wall_points(model, contacts, params, v6_free, theta_dt)
    n_walls = model.wall_normal.shape[0]
    group = cell * n_walls + model.wall_index
    count = jax.ops.segment_sum(closing.astype(v6_free.dtype), group, num_segments=model.mass.shape[0] * n_walls)
    scale = jnp.where(closing, model.wall_multiplicity / jnp.maximum(count[group], 1.0), 1.0)
    if scene.wall_friction:
        inv_i = tuple(vec.at(row, cell) for row in vec.rows(inv_inertia))
        inv_m = 1.0 / model.mass[cell]
        diag = [inv_m + vec.dot(a, vec.matvec(inv_i, a)) for a in contacts.wall_ang]
        scale = jnp.where(closing, scale * diag[0] / jnp.maximum(jnp.maximum(diag[1], diag[2]), diag[0]), scale)
    return dataclasses.replace(contacts, wall_rho=contacts.wall_rho * scale)


def contact_problem(model, contacts, params, scene, v_free, w_free, inv_inertia, start, dt):
    """``(data, start)``: the solver's problem of a posed step (the rows with their contact law's
    bias and active points, rounded to float32 with ``Solver(coefficients="float32")``) and the
    warm start masked to the active points; the arguments as ``solve_contacts`` takes them.
    ``_project_step(scene, data, impulses)`` is then the projected Jacobi map of the step."""
    theta_dt = scene.theta * dt
    v6_free = jnp.concatenate([v_free, w_free], axis=1)
    if scene.solver.wall_multiplicity == "closing":
        contacts = _closing_wall_steps(model, contacts, params, scene, v6_free, inv_inertia, theta_dt)
    data = {"model": model, "contacts": contacts, "v6_free": v6_free, "inv_inertia": inv_inertia,
            "inv_mass": (1.0 / model.mass)[:, None],
            "mu_cells": params.mu_cells, "mu_walls": params.mu_walls}
    if scene.contact_law == "gap":
        face_active, wall_active = contacts.face_mask, contacts.wall_mask
        beta = scene.contact_correction

        def bias(g):
            return (jnp.maximum(g, 0.0) + beta * jnp.minimum(g, 0.0)) / theta_dt

        face_bias, wall_bias = bias(contacts.face_gap), bias(contacts.wall_gap)
    else:
        uf_free, uw_free = relative_velocities(model, contacts, v6_free)[:2]
        face_active = contacts.face_mask & (contacts.face_gap + theta_dt * uf_free[0] <= 0)
        wall_active = contacts.wall_mask & (contacts.wall_gap + theta_dt * uw_free[0] <= 0)
        face_bias, wall_bias = 0.0, 0.0
    data.update(face_active=face_active, wall_active=wall_active, face_bias=face_bias, wall_bias=wall_bias)
    if scene.solver.coefficients == "float32":
        data = _rounded(data)
    start = (jnp.where(face_active, start[0], 0.0), jnp.where(wall_active, start[1], 0.0)) + tuple(start[2:])
    return data, start


def solve_contacts(model, contacts, params, scene, v_free, w_free, inv_inertia, start, dt, remat=False):
    """Impulses and end-of-step velocities.

    Args:
        v_free, w_free: ``[n, 3]`` velocities without contact impulses.
        inv_inertia: world-frame inverse inertia (rows, components ``[n]``: ``dynamics.vec``).
        start: the starting impulses (the warm start), a tuple ``(face [m, b, k], wall [m, w])``
            with ``bond [c, b]`` third when ``contacts`` has dashpot rows (``dynamics.dashpots``:
            unconstrained rows, updated like the others and never projected).
        remat: checkpoint each iteration (for reverse mode; the unrolled derivative only).

    Returns:
        ``(impulses, velocity, angular_velocity, iterations, residual)``, impulses a tuple
        like ``start``.
    """
    data, start = contact_problem(model, contacts, params, scene, v_free, w_free, inv_inertia, start, dt)
    if scene.solver.derivative == "implicit":
        impulses, iters, res = _implicit(scene)(data, start)
    elif _uses_kernel(scene, contacts):
        impulses, iters, res = _unrolled(scene, remat)(data, start)
    else:
        impulses, iters, res = _iterate(scene, data, start, remat)
    v6 = _velocities(data, impulses)
    return impulses, v6[:, :3], v6[:, 3:], iters, res
