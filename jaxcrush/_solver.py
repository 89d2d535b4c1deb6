"""Projected Jacobi for the frictional contact problem of one Moreau-Jean step (device side).

Unknowns: the impulses P at every contact point. With u = u_free + W P (W = H^T M^-1 H, the
Delassus operator) the conditions are Moreau's: a point is active when its gap, predicted to
the end of the step from the free motion, closes (``g + theta dt u_free_n <= 0``); an active
point obeys Signorini's condition on the end-of-step velocity (inelastic impacts) and
Coulomb's law in De Saxce's form, an inactive one carries nothing:

    u_n >= 0,  P_n >= 0,  P_n u_n = 0,  P in K_mu,
    -(u_n + mu |u_t|, u_t) in the normal cone of K_mu at P.

(A position-level condition on the end-of-step gap would make impacts elastic for
theta = 1/2; at the velocity level they are inelastic for every theta.)

Jacobi: every point at once, ``P <- proj_K(P - rho u~)`` with ``rho = omega / W_nn`` (W_nn
the point's effective inverse mass along its normal, omega = relaxation / lambda_max(D^-1 W)),
then the velocities from the new impulses. The loop has a fixed length (``max_iter``) and
freezes once the relative impulse change falls below ``tol``, so it vmaps and differentiates;
the iteration count and the last residual are returned.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._contacts import impulses_to_cells, relative_velocities

__all__ = ["project_cone", "solve_contacts"]


def _safe_norm(x):
    s = jnp.sum(x * x, axis=-1)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def project_cone(x, mu):
    """Euclidean projection of ``x [..., 3]`` (n, t, s) onto ``{|P_t| <= mu P_n}``."""
    xn, xt = x[..., 0], x[..., 1:]
    nt = _safe_norm(xt)
    inside = nt <= mu * xn
    polar = mu * nt <= -xn
    pn = (xn + mu * nt) / (1.0 + mu * mu)
    scale = jnp.where(nt > 0, mu * pn / jnp.where(nt > 0, nt, 1.0), 0.0)
    side = jnp.concatenate([pn[..., None], scale[..., None] * xt], axis=-1)
    out = jnp.where(inside[..., None], x, side)
    return jnp.where(polar[..., None], 0.0, out)


def _local_update(impulse, u, active, rho, mu, frictional):
    un = u[..., 0]
    if frictional:
        ut = u[..., 1:]
        target = jnp.concatenate([(un + mu * _safe_norm(ut))[..., None], ut], axis=-1)
        new = project_cone(impulse - rho[..., None] * target, mu)
    else:
        new = jnp.maximum(impulse[..., 0] - rho * un, 0.0)[..., None]
    return jnp.where(active[..., None], new, 0.0)


def solve_contacts(model, contacts, params, scene, v_free, w_free, inv_inertia, face0, wall0, dt):
    """Impulses and end-of-step velocities.

    Args:
        v_free, w_free: ``[n, 3]`` velocities without contact impulses.
        inv_inertia: ``[n, 3, 3]`` world-frame inverse inertia.
        face0 ``[b, k, m]``, wall0 ``[w, m]``: starting impulses (the warm start).

    Returns:
        ``(face_impulse, wall_impulse, velocity, angular_velocity, iterations, residual)``.
    """
    inv_mass = (1.0 / model.mass)[:, None]
    theta_dt = scene.theta * dt
    uf_free, uw_free = relative_velocities(model, contacts, v_free, w_free)
    face_active = contacts.face_mask & (contacts.face_gap + theta_dt * uf_free[..., 0] <= 0)
    wall_active = contacts.wall_mask & (contacts.wall_gap + theta_dt * uw_free[:, 0] <= 0)
    face0 = jnp.where(face_active[..., None], face0, 0.0)
    wall0 = jnp.where(wall_active[..., None], wall0, 0.0)
    tol = scene.solver.tol
    tiny = jnp.finfo(v_free.dtype).tiny

    def velocities(pf, pw):
        lin, ang = impulses_to_cells(model, contacts, pf, pw)
        return v_free + lin * inv_mass, w_free + jnp.einsum("nij,nj->ni", inv_inertia, ang)

    def body(_, carry):
        pf, pw, done, iters, res = carry
        v, w = velocities(pf, pw)
        uf, uw = relative_velocities(model, contacts, v, w)
        nf = _local_update(pf, uf, face_active, contacts.face_rho, params.mu_cells, scene.cell_friction)
        nw = _local_update(pw, uw, wall_active, contacts.wall_rho, params.mu_walls, scene.wall_friction)
        change = jnp.sum((nf - pf) ** 2) + jnp.sum((nw - pw) ** 2)
        size = jnp.sum(nf**2) + jnp.sum(nw**2)
        new_res = jnp.sqrt(change / (size + tiny))
        pf = jnp.where(done, pf, nf)
        pw = jnp.where(done, pw, nw)
        res = jnp.where(done, res, new_res)
        iters = iters + jnp.where(done, 0, 1)
        done = done | (new_res <= tol)
        return pf, pw, done, iters, res

    init = (face0, wall0, jnp.zeros((), bool), jnp.zeros((), jnp.int32), jnp.zeros((), v_free.dtype))
    pf, pw, _, iters, res = jax.lax.fori_loop(0, scene.solver.max_iter, body, init)
    v, w = velocities(pf, pw)
    return pf, pw, v, w, iters, res
