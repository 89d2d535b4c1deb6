"""Differentiable physical parameters (a pytree of floats)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

__all__ = ["Params", "stack_params"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    """Physical parameters in the paper's units (d = 1, m = 1, k* = 1, tau = sqrt(m / (k* d))).

    Every field is a float (or an array broadcastable against the bonds, for the bond
    fields), and differentiable.

    Attributes:
        k_n: normal cohesive stress scale k_n* (bond stiffness k_n = k_n* S / l0).
        k_t: tangential cohesive stress scale k_t* = k_s* (0 in case B).
        sigma_n: tensile strength sigma_n,r (break at Delta_n = l0 sigma_n / k_n*).
        sigma_t: shear strength sigma_t,r = sigma_s,r (unused without tangential bonds).
        damping: damping ratio xi of every bond component (eta = 2 xi sqrt(k m_red)); 1 = critical.
        mu_cells: Coulomb friction between cells (used where the scene has cell friction).
        mu_walls: Coulomb friction between cells and walls.
        velocity: speed V of the moving walls (units of d / tau).
        break_width: width of the smooth model's damage ramp in load-to-strength ratio
            (``Scene(bond_breakage="smooth")`` only; the brittle model as it goes to 0).
    """

    k_n: float = 1.0
    k_t: float = 1.0
    sigma_n: float = 5e-3
    sigma_t: float = 5e-3
    damping: float = 1.0
    mu_cells: float = 0.0
    mu_walls: float = 0.3
    velocity: float = 1e-4
    break_width: float = 0.05

    @classmethod
    def for_case(cls, case: str = "A", **overrides) -> "Params":
        """The paper's case A (k_t* = k_n*, mu_pp = 0, mu_pw = 0.3) or case B (k_t* = 0,
        mu_pp = mu_pw = 0.3); both with sigma_r = 5e-3 k* and V = 1e-4."""
        if case == "A":
            base = {}
        elif case == "B":
            base = dict(k_t=0.0, mu_cells=0.3)
        else:
            raise ValueError(f"case must be 'A' or 'B', got {case!r}")
        return cls(**{**base, **overrides})

    def replace(self, **changes) -> "Params":
        return dataclasses.replace(self, **changes)

    def check(self, scene) -> None:
        """Raise ``ValueError`` for values out of range or contradicting the scene's terms."""
        rules = {
            "k_n": (lambda x: x > 0, "> 0"),
            "k_t": (lambda x: x >= 0, ">= 0"),
            "sigma_n": (lambda x: x > 0, "> 0"),
            "sigma_t": (lambda x: x > 0, "> 0"),
            "damping": (lambda x: x >= 0, ">= 0"),
            "mu_cells": (lambda x: x >= 0, ">= 0"),
            "mu_walls": (lambda x: x >= 0, ">= 0"),
            "velocity": (lambda x: x > 0, "> 0"),
            "break_width": (lambda x: x > 0, "> 0"),
        }
        for name, (ok, allowed) in rules.items():
            value = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(value)) or not np.all(ok(value)):
                raise ValueError(f"Params.{name} must be finite and {allowed}, got {_show(value)}")
        if scene.bond_tangential and np.any(np.asarray(self.k_t) == 0):
            raise ValueError(
                "Params.k_t = 0 but the scene has tangential bond terms (bond_tangential=True); "
                "use the case-B scene (Scene.diametral(case='B')) or k_t > 0"
            )
        if not scene.bond_tangential and np.any(np.asarray(self.k_t) != 0):
            raise ValueError(
                f"Params.k_t = {_show(np.asarray(self.k_t))} but the scene has no tangential bond "
                "terms (bond_tangential=False, case B); set k_t = 0 or use a case-A scene"
            )
        if not scene.cell_friction and np.any(np.asarray(self.mu_cells) != 0):
            raise ValueError(
                f"Params.mu_cells = {_show(np.asarray(self.mu_cells))} but the scene has no "
                "friction between cells (cell_friction=False); set it to 0 or use cell_friction=True"
            )
        if not scene.wall_friction and np.any(np.asarray(self.mu_walls) != 0):
            raise ValueError(
                f"Params.mu_walls = {_show(np.asarray(self.mu_walls))} but the scene has no wall "
                "friction (wall_friction=False); set it to 0 or use wall_friction=True"
            )


def _show(value: np.ndarray) -> str:
    return f"{float(value):g}" if value.ndim == 0 else f"an array with range [{value.min():g}, {value.max():g}]"


def stack_params(params: list[Params], n_bonds: list[int], capacity: int) -> Params:
    """Params of a batch on a leading member axis; per-bond fields padded to ``capacity``
    (with 1, harmless on the broken padded bonds)."""
    def stack(*values):
        arrays = [np.asarray(v, dtype=float) for v in values]
        if all(a.ndim == 0 for a in arrays):
            return np.stack(arrays)
        return np.stack([np.pad(np.broadcast_to(a, (n,)), (0, capacity - n), constant_values=1.0)
                         for a, n in zip(arrays, n_bonds)])

    return jax.tree_util.tree_map(stack, *params)
