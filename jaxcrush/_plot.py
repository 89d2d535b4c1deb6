"""Figures (matplotlib, PNG) of a run."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_force_displacement"]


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
