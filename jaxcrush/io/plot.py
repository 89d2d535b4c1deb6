"""Figures (matplotlib, PNG) of a run."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_force_displacement", "plot_broken_bonds", "plot_sweep"]


def plot_force_displacement(result, path) -> None:
    """Every wall's normal force against the top-wall displacement, with the broken-bond count
    on a second axis (the paper's figure "mech")."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    x = result.top_displacement
    for i, name in enumerate(result.wall_names):
        ax.plot(x, result.wall_normal_force[:, i], label=f"{name} wall")
    ax.axvline(result.delta_crit, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("top-wall displacement / d")
    ax.set_ylabel("force / (k* d^2)")
    ax.ticklabel_format(style="sci", scilimits=(-3, 3))
    twin = ax.twinx()
    twin.plot(x, result.broken_count.sum(axis=1), "k--", lw=1, label="broken bonds")
    twin.set_ylabel("broken bonds")
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="upper left", fontsize=8)
    ax.set_title(f"Fmax = {result.fmax:.4g} at {result.delta_crit:.3g} d")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_broken_bonds(tess, result, path) -> None:
    """The broken bonds on the cross-section: each broken face's centroid projected on the
    (x, y) plane, coloured by break mode, over the outline of the grain."""
    import numpy as np

    fig, ax = plt.subplots(figsize=(5.2, 5.2), dpi=120)
    phi = np.linspace(0, 2 * np.pi, 400)
    r = 0.5 * (tess.domain.vertices[:, 0].max() - tess.domain.vertices[:, 0].min())
    ax.plot(r * np.cos(phi), r * np.sin(phi), color="0.6", lw=0.8)
    broken = result.bond_break_step >= 0
    xy = tess.face_centroid[broken][:, :2]
    mode = result.bond_break_mode[broken]
    for m, (name, colour) in enumerate((("tension", "C3"), ("shear t", "C0"), ("shear s", "C2"))):
        sel = mode == m
        if sel.any():
            ax.scatter(xy[sel, 0], xy[sel, 1], s=6, color=colour, label=f"{name} ({sel.sum()})")
    ax.set_aspect("equal")
    ax.set_xlabel("x / d")
    ax.set_ylabel("y / d")
    ax.set_title(f"{int(broken.sum())} broken bonds of {len(broken)}")
    if broken.any():
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_sweep(x, fmax, groups, xlabel: str, path) -> None:
    """Fmax against a grid axis ``x`` ``[n]``: the mean and standard deviation over the
    members sharing an ``x`` within each group (``groups [n]`` labels, e.g. the case)."""
    import numpy as np

    x, fmax, groups = np.asarray(x, float), np.asarray(fmax, float), np.asarray(groups, str)
    fig, ax = plt.subplots(figsize=(6.0, 4.2), dpi=120)
    for g in sorted(set(groups)):
        sel = groups == g
        xs = np.unique(x[sel])
        mean = [fmax[sel & (x == v)].mean() for v in xs]
        std = [fmax[sel & (x == v)].std() for v in xs]
        ax.errorbar(xs, mean, yerr=std, marker="o", capsize=3, label=g or None)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("Fmax / (k* d^2)")
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    if any(groups):
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
