"""The device-side model: padded arrays built once on the host from a tessellation and a scene.

Nothing here is differentiated; the physical parameters live in ``Params`` and enter the
step as traced values. Padding (for ensembles) is masked: a padded cell has unit mass and no
interaction, a padded bond starts broken, a padded contact point never carries an impulse.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..grain import polygons as geo
from .contact_points import face_points, wall_candidates
from ..dynamics.pytree import pytree_dataclass

__all__ = ["Model", "build_model", "pad_model", "capacities", "stack_models", "to_device"]


@pytree_dataclass
class Model:
    """Arrays of one sample (shapes below) or a batch of them (a leading member axis).

    Cells ``[n]``: ``mass``, ``inertia`` ``[n, 3, 3]`` (world frame, reference configuration,
    about the centroid), ``inv_inertia``, ``cell_mask``.

    Bonds = interior faces ``[b]``: ``bond_cells [b, 2]`` (p, q), ``bond_length`` l0,
    ``bond_area`` S, ``bond_frame [b, 3, 3]`` (rows n0, t0, s0; n0 from p to q),
    ``bond_arm [b, 2, 3]`` seed minus centroid of p and of q, ``bond_mred`` reduced mass,
    ``bond_mask``.

    Face contact points ``[b, k]``: ``face_arm [b, k, 2, 3]`` point minus centroid of p and q,
    ``face_mask [b, k]``; a point of face i uses bond i's frame.

    Wall contact points ``[w]``: ``wall_cell``, ``wall_index``, ``wall_arm [w, 3]`` point
    minus centroid, ``wall_gap0 [w]`` initial gap, ``wall_mask``, ``wall_multiplicity [w]``
    (points of the same cell on the same wall; see ``dynamics.solver`` for its use).

    Walls ``[n_walls]``: ``wall_normal [n_walls, 3]`` (into the grain),
    ``wall_tangents [n_walls, 2, 3]``, ``wall_moving [n_walls]`` (1.0 or 0.0).

    Numerics: ``dt`` time step, ``jacobi_step`` = relaxation / lambda_max(D^-1 W).
    """

    mass: np.ndarray
    inertia: np.ndarray
    inv_inertia: np.ndarray
    cell_mask: np.ndarray
    bond_cells: np.ndarray
    bond_length: np.ndarray
    bond_area: np.ndarray
    bond_frame: np.ndarray
    bond_arm: np.ndarray
    bond_mred: np.ndarray
    bond_mask: np.ndarray
    face_arm: np.ndarray
    face_mask: np.ndarray
    wall_cell: np.ndarray
    wall_index: np.ndarray
    wall_arm: np.ndarray
    wall_gap0: np.ndarray
    wall_mask: np.ndarray
    wall_multiplicity: np.ndarray
    wall_normal: np.ndarray
    wall_tangents: np.ndarray
    wall_moving: np.ndarray
    dt: np.ndarray
    jacobi_step: np.ndarray

    @property
    def n_cells(self) -> int:
        return self.mass.shape[-1]

    @property
    def n_bonds(self) -> int:
        return self.bond_length.shape[-1]


def build_model(tess, scene) -> Model:
    """Host arrays (numpy, float64) for ``tess`` under ``scene``. ``dt`` and ``jacobi_step``
    are NaN here: both follow from this model's stability limit, and
    ``model.prepare.with_time_step`` sets them (``to_device`` refuses a model without them)."""
    density = 1.0 / tess.volume.sum()  # the grain's mass is the unit of mass
    mass = density * tess.volume
    inertia = density * tess.inertia
    cells = tess.face_cells
    centroid = tess.centroid
    n0 = tess.face_normal
    t0, s0 = geo.plane_basis(n0)
    frame = np.stack([n0, t0, s0], axis=1)
    arm = np.stack([tess.seeds[cells[:, 0]] - centroid[cells[:, 0]],
                    tess.seeds[cells[:, 1]] - centroid[cells[:, 1]]], axis=1)
    length = np.linalg.norm(tess.seeds[cells[:, 1]] - tess.seeds[cells[:, 0]], axis=1)
    mp, mq = mass[cells[:, 0]], mass[cells[:, 1]]

    pts, pmask = face_points(tess, scene.points_per_face)
    face_arm = np.stack([pts - centroid[cells[:, 0]][:, None], pts - centroid[cells[:, 1]][:, None]], axis=2)
    face_arm = np.where(pmask[:, :, None, None], face_arm, 0.0)

    if scene.gaps_in_zeta0:
        raise ValueError("the scene has wall gaps in units of zeta0: run it through simulate or "
                         "simulate_ensemble (which find zeta0), or convert them with scene.with_zeta0(zeta0)")
    w_cell, w_index, w_arm, w_gap = [], [], [], []
    for i, wall in enumerate(scene.walls):
        c, x, g = wall_candidates(tess, np.array(wall.normal), wall.gap, scene.wall_window)
        w_cell.append(c)
        w_index.append(np.full(len(c), i))
        w_arm.append(x - centroid[c])
        w_gap.append(g)
    w_normal = np.array([w.normal for w in scene.walls]).reshape(-1, 3)
    e1, e2 = geo.plane_basis(w_normal)
    return Model(
        mass=mass,
        inertia=inertia,
        inv_inertia=np.linalg.inv(inertia),
        cell_mask=np.ones(len(mass), bool),
        bond_cells=cells.astype(np.int32),
        bond_length=length,
        bond_area=tess.face_area.copy(),
        bond_frame=frame,
        bond_arm=arm,
        bond_mred=mp * mq / (mp + mq),
        bond_mask=np.ones(len(length), bool),
        face_arm=face_arm,
        face_mask=pmask,
        wall_cell=np.concatenate(w_cell + [np.zeros(0)]).astype(np.int32),
        wall_index=np.concatenate(w_index + [np.zeros(0)]).astype(np.int32),
        wall_arm=np.concatenate(w_arm + [np.zeros((0, 3))]),
        wall_gap0=np.concatenate(w_gap + [np.zeros(0)]),
        wall_mask=np.ones(sum(len(c) for c in w_cell), bool),
        wall_multiplicity=_group_sizes(np.concatenate(w_cell + [np.zeros(0)]), np.concatenate(w_index + [np.zeros(0)])),
        wall_normal=w_normal,
        wall_tangents=np.stack([e1, e2], axis=1),
        wall_moving=np.array([1.0 if w.moving else 0.0 for w in scene.walls], dtype=float),
        dt=np.asarray(np.nan),
        jacobi_step=np.asarray(np.nan),
    )


def _group_sizes(cell, wall) -> np.ndarray:
    """``[w]`` how many wall points share each point's (cell, wall)."""
    if len(cell) == 0:
        return np.zeros(0)
    _, inverse, counts = np.unique(np.c_[cell, wall], axis=0, return_inverse=True, return_counts=True)
    return counts[inverse.ravel()].astype(float)


def capacities(model: Model) -> dict:
    """The padded sizes of a model: cells, bonds, points per face, wall points."""
    return dict(
        n_cells=model.mass.shape[0],
        n_bonds=model.bond_length.shape[0],
        points_per_face=model.face_mask.shape[1],
        n_wall_points=model.wall_cell.shape[0],
    )


def pad_model(model: Model, n_cells: int, n_bonds: int, points_per_face: int, n_wall_points: int) -> Model:
    """``model`` padded to the given capacities (each at least the model's own size)."""
    have = capacities(model)
    want = dict(n_cells=n_cells, n_bonds=n_bonds, points_per_face=points_per_face, n_wall_points=n_wall_points)
    for key, value in want.items():
        if value < have[key]:
            raise ValueError(f"cannot pad {key}={have[key]} down to {value}")
    dc, db, dk, dw = (want[k] - have[k] for k in ("n_cells", "n_bonds", "points_per_face", "n_wall_points"))

    def grow(a, pad_width, value=0):
        return np.pad(a, pad_width + [(0, 0)] * (a.ndim - len(pad_width)), constant_values=value)

    eye = np.broadcast_to(np.eye(3), (dc, 3, 3))
    # Padded bonds join cell 0 to itself, start broken and have unit length and area, so
    # that every derived quantity stays finite.
    return model.replace(
        mass=grow(model.mass, [(0, dc)], 1.0),
        inertia=np.concatenate([model.inertia, eye]),
        inv_inertia=np.concatenate([model.inv_inertia, eye]),
        cell_mask=grow(model.cell_mask, [(0, dc)], False),
        bond_cells=grow(model.bond_cells, [(0, db)], 0),
        bond_length=grow(model.bond_length, [(0, db)], 1.0),
        bond_area=grow(model.bond_area, [(0, db)], 1.0),
        bond_frame=np.concatenate([model.bond_frame, np.broadcast_to(np.eye(3), (db, 3, 3))]),
        bond_arm=grow(model.bond_arm, [(0, db)]),
        bond_mred=grow(model.bond_mred, [(0, db)], 1.0),
        bond_mask=grow(model.bond_mask, [(0, db)], False),
        face_arm=grow(model.face_arm, [(0, db), (0, dk)]),
        face_mask=grow(model.face_mask, [(0, db), (0, dk)], False),
        wall_cell=grow(model.wall_cell, [(0, dw)], 0),
        wall_index=grow(model.wall_index, [(0, dw)], 0),
        wall_arm=grow(model.wall_arm, [(0, dw)]),
        wall_gap0=grow(model.wall_gap0, [(0, dw)], 1.0),
        wall_mask=grow(model.wall_mask, [(0, dw)], False),
        wall_multiplicity=grow(model.wall_multiplicity, [(0, dw)], 1.0),
    )


def stack_models(models) -> Model:
    """Host models padded to their common capacities and stacked on a leading member axis."""
    caps = [capacities(m) for m in models]
    common = {k: max(c[k] for c in caps) for k in caps[0]}
    padded = [pad_model(m, **common) for m in models]
    return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *padded)


def to_device(model: Model, dtype) -> Model:
    """``model`` as JAX arrays: floats in ``dtype``, integers int32, masks bool."""
    if np.isnan(model.dt).any() or np.isnan(model.jacobi_step).any():
        raise ValueError("the model has no time step yet: set it with model.prepare.with_time_step")

    def cast(a):
        a = np.asarray(a)
        if a.dtype == bool:
            return jnp.asarray(a)
        if np.issubdtype(a.dtype, np.integer):
            return jnp.asarray(a, jnp.int32)
        return jnp.asarray(a, dtype)

    return jax.tree_util.tree_map(cast, model)
