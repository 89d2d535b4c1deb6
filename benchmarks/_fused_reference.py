"""A fused reference loop of the contact solve (numba, one thread): the floor of an iteration.

Each iteration is two passes over the rows, as a hand-written kernel would do it: the
impulses onto the cells (one sequential sweep over faces, walls and dashpot rows), then the
point updates (relative velocities, projection and the APGD extrapolation, point by point).
It computes what ``dynamics.solver`` computes (same rows, same order of the restart test), so
its impulses are checked against the JAX solve before it is timed. Benchmarks only: numba is
not a dependency of jaxcrush (``pip install numba``).
"""

from __future__ import annotations

import math
import time

import numpy as np

try:
    import numba
except ImportError:  # the benchmark reports the reference as unavailable
    numba = None


def pack(scene, model, params, posed):
    """The posed problem as plain float64/int arrays for the kernel."""
    c = posed.contacts
    a = lambda x: np.ascontiguousarray(np.asarray(x, np.float64))  # noqa: E731
    b, k = np.asarray(c.face_gap).shape
    mf, mw = len(c.face_frame), len(c.wall_frame)
    theta_dt = scene.theta * float(model.dt)
    beta = scene.contact_correction

    def bias(g):
        g = np.asarray(g, np.float64)
        return (np.maximum(g, 0.0) + beta * np.minimum(g, 0.0)) / theta_dt

    frame = np.stack([np.stack([a(c.face_frame[m][i]) for i in range(3)], -1) for m in range(mf)], 1)  # [b, m, 3]
    ang = np.stack([np.stack([np.stack([a(c.face_ang[s][m][i]) for i in range(3)], -1) for m in range(mf)], 2)
                    for s in (0, 1)], 2)  # [b, k, 2, m, 3]
    wall_frame = np.stack([np.stack([a(c.wall_frame[m][i]) for i in range(3)], -1) for m in range(mw)], 1)
    wall_ang = np.stack([np.stack([a(c.wall_ang[m][i]) for i in range(3)], -1) for m in range(mw)], 1)
    inv_i = np.stack([np.stack([a(x) for x in row], -1) for row in posed.inv_inertia], -2)  # [n, 3, 3]
    d = c.dashpots
    nd = 0 if d is None else len(d.frame)
    if d is None:
        d_frame = np.zeros((b, 0, 3)); d_ang = np.zeros((b, 2, 0, 3)); d_rho = d_decay = np.zeros((b, 0))
        d_mask = np.zeros(b, np.bool_)
    else:
        d_frame = np.stack([np.stack([a(d.frame[m][i]) for i in range(3)], -1) for m in range(nd)], 1)
        d_ang = np.stack([np.stack([np.stack([a(d.ang[s][m][i]) for i in range(3)], -1) for m in range(nd)], 1)
                          for s in (0, 1)], 1)
        d_rho, d_decay = a(np.asarray(d.rho).T), a(np.asarray(d.decay).T)
        d_mask = np.asarray(d.mask, np.bool_)
    start = [np.asarray(s, np.float64) for s in posed.start]
    face_mask = np.asarray(c.face_mask, np.bool_)
    wall_mask = np.asarray(c.wall_mask, np.bool_)
    return dict(
        p=np.asarray(model.bond_cells[:, 0], np.int64), q=np.asarray(model.bond_cells[:, 1], np.int64),
        wc=np.asarray(model.wall_cell, np.int64), inv_mass=1.0 / a(model.mass), inv_i=inv_i,
        v6_free=np.concatenate([a(posed.v_free), a(posed.w_free)], 1),
        frame=frame, ang=ang, face_bias=bias(c.face_gap), face_rho=a(np.broadcast_to(np.asarray(c.face_rho), (b, k))),
        face_mask=face_mask, wall_frame=wall_frame, wall_ang=wall_ang, wall_bias=bias(c.wall_gap),
        wall_speed=a(c.wall_speed), wall_rho=a(c.wall_rho), wall_mask=wall_mask,
        d_frame=d_frame, d_ang=d_ang, d_rho=d_rho, d_decay=d_decay, d_mask=d_mask,
        mu_f=float(params.mu_cells), mu_w=float(params.mu_walls),
        fric_f=bool(scene.cell_friction), fric_w=bool(scene.wall_friction),
        pf=np.ascontiguousarray(np.where(face_mask, start[0], 0.0).transpose(1, 2, 0)),  # [b, k, m]
        pw=np.ascontiguousarray(np.where(wall_mask, start[1], 0.0).T),  # [w, m]
        pd=np.ascontiguousarray(start[2].T) if nd else np.zeros((b, 0)),
    )


if numba is not None:
    @numba.njit(cache=True, fastmath=False)
    def _project(xn, xt, xs, mu):
        nt = math.sqrt(xt * xt + xs * xs)
        if nt <= mu * xn:
            return xn, xt, xs
        if mu * nt <= -xn:
            return 0.0, 0.0, 0.0
        side = (xn + mu * nt) / (1.0 + mu * mu)
        scale = mu * side / nt if nt > 0 else 0.0
        return side, scale * xt, scale * xs

    @numba.njit(cache=True, fastmath=False)
    def _cell_impulses(out, p, q, wc, frame, ang, face_mask, yf, wall_frame, wall_ang, wall_mask, yw,
                       d_frame, d_ang, d_mask, yd):
        out[:] = 0.0
        b, k, mf = yf.shape
        for f in range(b):
            l0 = l1 = l2 = 0.0
            p0 = p1 = p2 = 0.0
            q0 = q1 = q2 = 0.0
            for j in range(k):
                if face_mask[f, j]:
                    for m in range(mf):
                        pm = yf[f, j, m]
                        l0 += pm * frame[f, m, 0]
                        l1 += pm * frame[f, m, 1]
                        l2 += pm * frame[f, m, 2]
                        p0 += pm * ang[f, j, 0, m, 0]
                        p1 += pm * ang[f, j, 0, m, 1]
                        p2 += pm * ang[f, j, 0, m, 2]
                        q0 += pm * ang[f, j, 1, m, 0]
                        q1 += pm * ang[f, j, 1, m, 1]
                        q2 += pm * ang[f, j, 1, m, 2]
            if d_mask[f]:
                for m in range(yd.shape[1]):
                    pm = yd[f, m]
                    l0 += pm * d_frame[f, m, 0]
                    l1 += pm * d_frame[f, m, 1]
                    l2 += pm * d_frame[f, m, 2]
                    p0 += pm * d_ang[f, 0, m, 0]
                    p1 += pm * d_ang[f, 0, m, 1]
                    p2 += pm * d_ang[f, 0, m, 2]
                    q0 += pm * d_ang[f, 1, m, 0]
                    q1 += pm * d_ang[f, 1, m, 1]
                    q2 += pm * d_ang[f, 1, m, 2]
            cq, cp = q[f], p[f]
            out[cq, 0] += l0
            out[cq, 1] += l1
            out[cq, 2] += l2
            out[cq, 3] += q0
            out[cq, 4] += q1
            out[cq, 5] += q2
            out[cp, 0] -= l0
            out[cp, 1] -= l1
            out[cp, 2] -= l2
            out[cp, 3] -= p0
            out[cp, 4] -= p1
            out[cp, 5] -= p2
        for w in range(wc.shape[0]):
            if wall_mask[w]:
                c = wc[w]
                for m in range(yw.shape[1]):
                    pm = yw[w, m]
                    for i in range(3):
                        out[c, i] += pm * wall_frame[w, m, i]
                        out[c, 3 + i] += pm * wall_ang[w, m, i]

    @numba.njit(cache=True, fastmath=False, inline="always")
    def _update(y, prev, at, u0, u1, u2, un, rho, mu, active, frictional, beta, m_rows):
        """One point (``at``: its index in the arrays' leading axes): the projected step from
        y, then the extrapolation; writes y and prev there (indices, not views: a view costs
        numba a reference count per point)."""
        if not active:
            n0 = n1 = n2 = 0.0
        elif frictional:
            slip = math.sqrt(u1 * u1 + u2 * u2)
            n0, n1, n2 = _project(y[at + (0,)] - rho * (un + mu * slip), y[at + (1,)] - rho * u1, y[at + (2,)] - rho * u2, mu)
        else:
            n0, n1, n2 = max(y[at + (0,)] - rho * un, 0.0), 0.0, 0.0
        turn = (y[at + (0,)] - n0) * (n0 - prev[at + (0,)])
        if m_rows == 3:
            turn += (y[at + (1,)] - n1) * (n1 - prev[at + (1,)]) + (y[at + (2,)] - n2) * (n2 - prev[at + (2,)])
        g = 0.0 if turn > 0 else beta
        y[at + (0,)] = n0 + g * (n0 - prev[at + (0,)])
        prev[at + (0,)] = n0
        if m_rows == 3:
            y[at + (1,)] = n1 + g * (n1 - prev[at + (1,)])
            y[at + (2,)] = n2 + g * (n2 - prev[at + (2,)])
            prev[at + (1,)] = n1
            prev[at + (2,)] = n2

    @numba.njit(cache=True, fastmath=False)
    def _solve(iterations, apgd, p, q, wc, inv_mass, inv_i, v6_free, frame, ang, face_bias, face_rho, face_mask,
               wall_frame, wall_ang, wall_bias, wall_speed, wall_rho, wall_mask, d_frame, d_ang, d_rho, d_decay,
               d_mask, mu_f, mu_w, fric_f, fric_w, pf, pw, pd):
        n = v6_free.shape[0]
        b, k, mf = pf.shape
        mw = pw.shape[1]
        nd = pd.shape[1]
        yf, yw, yd = pf.copy(), pw.copy(), pd.copy()
        imp = np.zeros((n, 6))
        v = np.zeros((n, 6))
        u = np.zeros(3)
        new = np.zeros(3)
        t = 1.0
        for _ in range(iterations):
            _cell_impulses(imp, p, q, wc, frame, ang, face_mask, yf, wall_frame, wall_ang, wall_mask, yw,
                           d_frame, d_ang, d_mask, yd)
            for c in range(n):
                for i in range(3):
                    v[c, i] = v6_free[c, i] + imp[c, i] * inv_mass[c]
                    v[c, 3 + i] = v6_free[c, 3 + i] + (inv_i[c, i, 0] * imp[c, 3] + inv_i[c, i, 1] * imp[c, 4]
                                                       + inv_i[c, i, 2] * imp[c, 5])
            t_next = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * t * t))
            beta = (t - 1.0) / t_next if apgd else 0.0
            t = t_next
            for f in range(b):
                cq, cp = q[f], p[f]
                dv0 = v[cq, 0] - v[cp, 0]
                dv1 = v[cq, 1] - v[cp, 1]
                dv2 = v[cq, 2] - v[cp, 2]
                wq0, wq1, wq2 = v[cq, 3], v[cq, 4], v[cq, 5]
                wp0, wp1, wp2 = v[cp, 3], v[cp, 4], v[cp, 5]
                for j in range(k):
                    for m in range(mf):
                        u[m] = (frame[f, m, 0] * dv0 + frame[f, m, 1] * dv1 + frame[f, m, 2] * dv2
                                + ang[f, j, 1, m, 0] * wq0 + ang[f, j, 1, m, 1] * wq1 + ang[f, j, 1, m, 2] * wq2
                                - ang[f, j, 0, m, 0] * wp0 - ang[f, j, 0, m, 1] * wp1 - ang[f, j, 0, m, 2] * wp2)
                    _update(yf, pf, (f, j), u[0], u[1], u[2], u[0] + face_bias[f, j], face_rho[f, j], mu_f,
                            face_mask[f, j], fric_f, beta, mf)
                if nd:
                    for m in range(nd):
                        u0 = 0.0
                        for i in range(3):
                            u0 += (d_frame[f, m, i] * (v[cq, i] - v[cp, i]) + d_ang[f, 1, m, i] * v[cq, 3 + i]
                                   - d_ang[f, 0, m, i] * v[cp, 3 + i])
                        new[m] = yd[f, m] - d_rho[f, m] * u0 - d_decay[f, m] * yd[f, m] if d_mask[f] else 0.0
                    turn = 0.0
                    for m in range(nd):
                        turn += (yd[f, m] - new[m]) * (new[m] - pd[f, m])
                    g = 0.0 if turn > 0 else beta
                    for m in range(nd):
                        yd[f, m] = new[m] + g * (new[m] - pd[f, m])
                        pd[f, m] = new[m]
            for w in range(wc.shape[0]):
                c = wc[w]
                for m in range(mw):
                    u[m] = 0.0
                    for i in range(3):
                        u[m] += wall_frame[w, m, i] * v[c, i] + wall_ang[w, m, i] * v[c, 3 + i]
                u[0] -= wall_speed[w]
                _update(yw, pw, (w,), u[0], u[1], u[2], u[0] + wall_bias[w], wall_rho[w], mu_w, wall_mask[w], fric_w,
                        beta, mw)
        return pf, pw, pd


def fused_reference(scene, model, params, posed, iterations: int, repeats: int = 5):
    """``(seconds per iteration, impulses)`` of the fused loop on the posed problem (APGD or
    Jacobi as ``scene.solver.method``), or None without numba. Impulses as the solver returns
    them: ``(face [m, b, k], wall [m, w] (, bond [c, b]))``."""
    if numba is None:
        return None
    data = pack(scene, model, params, posed)
    apgd = scene.solver.method == "apgd"
    args = [data[key] for key in ("p", "q", "wc", "inv_mass", "inv_i", "v6_free", "frame", "ang", "face_bias",
                                  "face_rho", "face_mask", "wall_frame", "wall_ang", "wall_bias", "wall_speed",
                                  "wall_rho", "wall_mask", "d_frame", "d_ang", "d_rho", "d_decay", "d_mask", "mu_f",
                                  "mu_w", "fric_f", "fric_w")]
    starts = (data["pf"], data["pw"], data["pd"])

    def run(k):
        return _solve(k, apgd, *args, *(s.copy() for s in starts))

    run(1)
    times = {}
    for k in (1, iterations + 1):
        samples = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = run(k)
            samples.append(time.perf_counter() - t0)
        times[k] = float(np.median(samples))
    pf, pw, pd = out
    impulses = (pf.transpose(2, 0, 1), pw.T) + ((pd.T,) if pd.shape[1] else ())
    return (times[iterations + 1] - times[1]) / iterations, impulses
