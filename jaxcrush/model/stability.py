"""Host estimates of the explicit stability limit and of the Jacobi step (numpy/scipy).

Both are computed once, in the reference configuration with every bond intact.

* Bonds are explicit: a mode of stiffness omega^2 and damping c (in M^-1 K and M^-1 C) is
  stable under the splitting used by the step (drift, kick, drift) iff
  ``dt < 2 / c`` and ``dt^2 omega^2 + 2 c dt < 4``. Taking the largest eigenvalues of
  M^-1 K and M^-1 C together gives the conservative limit
  ``dt_lim = 4 / (c_max + sqrt(c_max^2 + 4 omega_max^2))``; with critical per-bond damping
  the damping term binds (docs/model.md section 6). Contacts only remove degrees of freedom, so
  they do not lower the limit.
* Projected Jacobi converges on the frictionless problem for steps below
  ``2 / lambda_max(D^-1 W)`` (W the Delassus operator H^T M^-1 H). D is its diagonal times
  each row's multiplicity (the points of the same face, or of the same cell on the same wall,
  whose rows are nearly parallel), which lowers lambda_max and so lengthens the step of the
  typical point several times with 4 points per face.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, eigsh

from ..grain import polygons as geo

__all__ = ["stability_limit", "cell_frequencies", "jacobi_lambda_max"]


def _mass_factor(model):
    """``L^-1`` (block-diagonal, sparse) with ``M = L L^T`` over (v, omega) of every cell."""
    n = model.mass.shape[0]
    chol = np.linalg.cholesky(model.inertia)
    inv_chol = np.linalg.inv(chol)
    blocks = np.zeros((n, 6, 6))
    blocks[:, :3, :3] = np.eye(3) / np.sqrt(model.mass)[:, None, None]
    blocks[:, 3:, 3:] = inv_chol
    return sp.block_diag(list(blocks), format="csr")


def _bond_rows(model, tangential: bool, frame_terms: bool):
    """Sparse ``B [rows, 6 n]`` mapping (v, omega) to the bond stretch rates dDelta/dt along
    n (and t, s), with the row's bond index.

    The rates are the relative velocities of the cohesion points along the frame, plus, with
    ``frame_terms`` (bond forces from the energy), the rotation of the frame with the mean
    rotation of the pair: ``l0 n0 . (omega_mid x e_i)``, omega_mid = (omega_p + omega_q) / 2.
    """
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    comps = (0, 1, 2) if tangential else (0,)
    rows, cols, vals, bond_of = [], [], [], []
    r = 0
    n_b = len(p)
    for c in comps:
        d = model.bond_frame[:, c, :]
        spin = 0.5 * model.bond_length[:, None] * np.cross(d, model.bond_frame[:, 0]) if frame_terms else 0.0
        ang_p = -np.cross(model.bond_arm[:, 0], d) + spin
        ang_q = np.cross(model.bond_arm[:, 1], d) + spin
        row = r + np.arange(n_b)
        for cell, lin, ang in ((p, -d, ang_p), (q, d, ang_q)):
            for j in range(3):
                rows += [row, row]
                cols += [6 * cell + j, 6 * cell + 3 + j]
                vals += [lin[:, j], ang[:, j]]
        bond_of.append(np.arange(n_b))
        r += n_b
    mat = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                        shape=(r, 6 * model.mass.shape[0]))
    return mat, np.concatenate(bond_of), comps


def _largest_eigenvalue(operator, n: int) -> float:
    op = LinearOperator((n, n), matvec=operator, dtype=float)
    # A fixed start vector: ARPACK's default is random, which would make dt (and so every
    # result) differ in the last digits from run to run.
    start = np.random.default_rng(0).uniform(0.5, 1.5, n)
    return float(eigsh(op, k=1, which="LA", tol=1e-4, v0=start, return_eigenvectors=False, maxiter=5000)[0])


def _bond_coefficients(model, params, bond, comps):
    """Per bond row: stiffness k and dashpot eta."""
    stiff = np.concatenate([
        (float(params.k_n) if c == 0 else float(params.k_t)) * model.bond_area / model.bond_length
        for c in comps
    ])
    return stiff, 2 * float(params.damping) * np.sqrt(stiff * model.bond_mred[bond])


def stability_limit(model, params, tangential: bool, frame_terms: bool, implicit_damping: bool = False) -> dict:
    """``{"dt_limit", "omega_max", "damping_max"}`` for the bonds of ``model`` under ``params``
    (``frame_terms``: the bond forces come from the energy, see ``_bond_rows``).

    ``omega_max^2`` and ``damping_max`` are the largest eigenvalues of M^-1 K and M^-1 C.
    With ``implicit_damping`` the dashpots are solved with the contacts and only the springs
    bound the step: ``dt_lim = 2 / omega_max`` (an implicit dashpot only widens a mode's limit,
    to ``(c + sqrt(c^2 + 4 omega^2)) / omega^2``).
    """
    b, bond, comps = _bond_rows(model, tangential, frame_terms)
    stiff, eta = _bond_coefficients(model, params, bond, comps)
    l_inv = _mass_factor(model)
    a = b @ l_inv.T  # the symmetric forms are L^-1 B^T diag B L^-T
    n = a.shape[1]
    lam_k = _largest_eigenvalue(lambda x: a.T @ (stiff * (a @ x)), n)
    lam_c = _largest_eigenvalue(lambda x: a.T @ (eta * (a @ x)), n) if np.any(eta > 0) else 0.0
    omega = np.sqrt(max(lam_k, 0.0))
    limit = 2.0 / omega if implicit_damping else 4.0 / (lam_c + np.sqrt(lam_c**2 + 4 * omega**2))
    return {"dt_limit": float(limit), "omega_max": float(omega), "damping_max": float(lam_c)}


def cell_frequencies(model, params, tangential: bool, frame_terms: bool) -> np.ndarray:
    """``[n]`` each cell's own bond frequency: the square root of the largest eigenvalue of its
    6 x 6 diagonal block of ``M^-1/2 K M^-1/2`` (its bonds' stiffness with its neighbours held
    fixed). The global ``omega_max`` of ``stability_limit`` is at least the largest of them."""
    b, bond, comps = _bond_rows(model, tangential, frame_terms)
    stiff, _ = _bond_coefficients(model, params, bond, comps)
    n = model.mass.shape[0]
    a = (b @ _mass_factor(model).T).tocoo()
    # Each row touches two cells: its 6-vector on each, then the sum of k a a^T per cell.
    key, where = np.unique(a.row.astype(np.int64) * n + a.col // 6, return_inverse=True)
    vectors = np.zeros((len(key), 6))
    vectors[where, a.col % 6] = a.data
    blocks = np.zeros((n, 6, 6))
    np.add.at(blocks, key % n, stiff[key // n, None, None] * vectors[:, :, None] * vectors[:, None, :])
    return np.sqrt(np.maximum(np.linalg.eigvalsh(blocks)[:, -1], 0.0))


def _contact_rows(model, face_friction: bool, wall_friction: bool):
    """Sparse ``H^T [rows, 6 n]`` (contact-point relative velocities from (v, omega)) and
    each row's multiplicity ``[rows]``."""
    n_cells = model.mass.shape[0]
    p, q = model.bond_cells[:, 0], model.bond_cells[:, 1]
    rows, cols, vals = [], [], []
    r = 0
    face, point = np.nonzero(model.face_mask)
    for c in ((0, 1, 2) if face_friction else (0,)):
        d = model.bond_frame[face, c, :]
        row = r + np.arange(len(face))
        for side, cell, sign in ((0, p[face], -1.0), (1, q[face], 1.0)):
            ang = np.cross(model.face_arm[face, point, side], d)
            for j in range(3):
                rows += [row, row]
                cols += [6 * cell + j, 6 * cell + 3 + j]
                vals += [sign * d[:, j], sign * ang[:, j]]
        r += len(face)
    mult = [np.tile(model.face_mask.sum(axis=1)[face], r // max(len(face), 1))]
    wall = np.flatnonzero(model.wall_mask)
    normals = model.wall_normal[model.wall_index[wall]]
    e1, e2 = geo.plane_basis(normals)
    for d in ((normals, e1, e2) if wall_friction else (normals,)):
        row = r + np.arange(len(wall))
        cell = model.wall_cell[wall]
        ang = np.cross(model.wall_arm[wall], d)
        for j in range(3):
            rows += [row, row]
            cols += [6 * cell + j, 6 * cell + 3 + j]
            vals += [d[:, j], ang[:, j]]
        r += len(wall)
        mult.append(model.wall_multiplicity[wall])
    mat = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                        shape=(r, 6 * n_cells))
    return mat, np.concatenate(mult).astype(float)


def jacobi_lambda_max(model, face_friction: bool, wall_friction: bool, dashpots: dict | None = None,
                      face_compliance: np.ndarray | None = None) -> float:
    """``lambda_max(D^-1 (W + C))`` for all rows of the step's problem in the reference
    configuration: the contact rows (D: the diagonal of W times the rows' multiplicities plus
    C; C = 0 for rigid contacts, ``face_compliance [b]`` on the face points' normal rows of
    compliant ones) and, with ``dashpots = {"params", "tangential", "dt"}``, the implicit
    dashpot rows (compliance C = 1 / (dt eta), multiplicity 1 + the face's points on the rows
    they share with them; the same D as ``dynamics.dashpots.dashpot_rows``; ``"springs"``: theta
    with implicit springs, whose ``theta dt k`` joins eta, ``dynamics.bonds.bond_row_eta``)."""
    rows, mult = _contact_rows(model, face_friction, wall_friction)
    compliance = np.zeros(rows.shape[0])
    if face_compliance is not None:
        face, _ = np.nonzero(model.face_mask)
        compliance[:len(face)] = face_compliance[face]  # the normal rows come first
    if dashpots is not None:
        b, bond, comps = _bond_rows(model, dashpots["tangential"], dashpots.get("frame_terms", False))
        stiff, eta = _bond_coefficients(model, dashpots["params"], bond, comps)
        admittance = dashpots["dt"] * (eta + dashpots.get("springs", 0.0) * dashpots["dt"] * stiff)
        keep = admittance > 0
        points = model.face_mask.sum(axis=1)[bond]
        shared = np.concatenate([np.full(len(model.bond_length), c == 0 or face_friction, float) for c in comps])
        rows = sp.vstack([rows, b[keep]], format="csr")
        mult = np.concatenate([mult, (1.0 + points * shared)[keep]])
        compliance = np.concatenate([compliance, 1.0 / admittance[keep]])
    h = rows @ _mass_factor(model).T
    diag = np.asarray(h.multiply(h).sum(axis=1)).ravel() * mult + compliance
    scale = 1.0 / np.sqrt(diag)
    hs = sp.diags(scale) @ h
    shift = scale**2 * compliance
    return _largest_eigenvalue(lambda x: hs @ (hs.T @ x) + shift * x, hs.shape[0])
