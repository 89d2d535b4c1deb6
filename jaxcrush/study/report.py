"""The reproduction report: the paper's figures (PNG) and ``report.md`` from a ``Study``."""

from __future__ import annotations

import math
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .._result import JITTER_WARNING  # noqa: E402
from .._version import __version__  # noqa: E402
from .claims import claim_runs, evaluate_claims  # noqa: E402
from .pictures import draw_scene, scene_groups, scene_key, scene_label  # noqa: E402

__all__ = ["write_report", "FIGURES"]

FIGURES = ("mech.png", "mech2.png", "mech3.png", "pipi.png", "patterns_4pts.png", "forces_4points_cent.png")


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mech(study, path):
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    twin = ax.twinx()
    for case, color in (("A", "tab:red"), ("B", "tab:blue")):
        for r in study.select(kind="alpha", case=case, alpha=0.0)[:1]:
            ax.plot(r.top_displacement, r.wall_normal_force[:, 0], color=color, label=f"case {case}: force")
            twin.plot(r.top_displacement, r.broken, "--", color=color, lw=1, label=f"case {case}: broken")
    ax.set_xlabel("top-wall displacement / d")
    ax.set_ylabel("top force / (k* d^2)")
    twin.set_ylabel("broken bonds")
    ax.legend(loc="upper left", fontsize=8)
    twin.legend(loc="lower right", fontsize=8)
    ax.set_title(f"diametral test, N = {study.cells}")
    _save(fig, path)


def _errorbar(ax, x, groups, key, **kw):
    mean = [np.mean([getattr(r, key) for r in g]) if g else np.nan for g in groups]
    std = [np.std([getattr(r, key) for r in g]) if g else np.nan for g in groups]
    ax.errorbar(x, mean, yerr=std, capsize=3, **kw)


def _mech2(study, path):
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    runs = study.size_sweep()
    sizes = sorted({r.n_cells for r in runs})
    groups = [[r for r in runs if r.n_cells == n] for n in sizes]
    for ax, key in zip(axes, ("fmax", "delta_crit")):
        if sizes:
            _errorbar(ax, sizes, groups, key, marker="o")
        ax.set_xlabel("N")
        ax.set_ylabel(key)
        ax.set_xscale("log")
    axes[0].set_title("size sweep (alpha = 0, case A)" if len(sizes) > 1 else "no size sweep run (--sizes)")
    _save(fig, path)


def _mech3(study, path):
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    alphas = sorted({r.alpha for r in study.runs if r.kind == "alpha"})
    for case, style in (("A", dict(marker="^", color="tab:red")), ("B", dict(marker="o", color="tab:blue"))):
        groups = [study.select(kind="alpha", case=case, alpha=a) for a in alphas]
        for ax, key in zip(axes, ("fmax", "delta_crit")):
            _errorbar(ax, np.degrees(alphas), groups, key, label=f"case {case}", **style)
    for ax, key in zip(axes, ("Fmax", "delta_crit")):
        ax.set_xlabel("alpha / deg")
        ax.set_ylabel(key)
        ax.legend(fontsize=8)
    _save(fig, path)


def _pipi(study, path):
    wanted = [0.0, math.pi / 6, math.pi / 3]
    alphas = sorted({r.alpha for r in study.runs if r.kind == "alpha"})
    chosen = [min(alphas, key=lambda a: abs(a - w)) for w in wanted] if alphas else []
    fig, axes = plt.subplots(2, max(len(chosen), 1), figsize=(3.2 * max(len(chosen), 1), 6.2), squeeze=False)
    for k, a in enumerate(chosen):
        runs = study.select(kind="alpha", case="A", alpha=a)
        if not runs:
            continue
        r = runs[0]
        sc = axes[0, k].scatter(*r.centroid_xy.T, c=r.horizontal_displacement, s=6, cmap="coolwarm")
        fig.colorbar(sc, ax=axes[0, k], shrink=0.7)
        axes[0, k].set_title(f"alpha = {math.degrees(a):.0f} deg: u_x")
        axes[1, k].scatter(*r.peak_broken_xy.T, s=4, c="k")
        axes[1, k].set_title(f"broken by the peak ({r.pattern})")
        for ax in axes[:, k]:
            ax.set_aspect("equal")
            ax.set_xlim(-0.52, 0.52)
            ax.set_ylim(-0.52, 0.52)
    _save(fig, path)


def _four(study, path_patterns, path_forces):
    runs = sorted(study.select(kind="four", replicate=0), key=lambda r: r.shift)
    fig, axes = plt.subplots(1, max(len(runs), 1), figsize=(3.2 * max(len(runs), 1), 3.4), squeeze=False)
    for ax, r in zip(axes[0], runs):
        ax.scatter(*r.peak_broken_xy.T, s=4, c="k")
        ax.set_title(f"shift {r.shift:g} zeta0: {r.pattern}", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(-0.52, 0.52)
        ax.set_ylim(-0.52, 0.52)
    _save(fig, path_patterns)
    fig, axes = plt.subplots(1, max(len(runs), 1), figsize=(3.6 * max(len(runs), 1), 3.4), squeeze=False)
    for ax, r in zip(axes[0], runs):
        for i, name in enumerate(r.wall_names):
            ax.plot(r.top_displacement, r.wall_normal_force[:, i], label=name)
        twin = ax.twinx()
        twin.plot(r.top_displacement, r.broken, "k--", lw=1)
        ax.set_title(f"shift {r.shift:g} zeta0", fontsize=9)
        ax.set_xlabel("top displacement / d")
        ax.legend(fontsize=7)
    _save(fig, path_forces)


def _run_times(study) -> str:
    """The runs' own times summed (per case), and the wall time of the call that wrote the study
    (a resumed study's last part only)."""
    cases = sorted({r.case for r in study.runs})
    per_case = ", ".join(f"case {c} {sum(r.wall_time for r in study.runs if r.case == c):.0f} s" for c in cases)
    return (f"their run times summing to {sum(r.wall_time for r in study.runs):.0f} s"
            + (f" ({per_case})" if len(cases) > 1 else "") + f", the last call {study.wall_time:.0f} s of wall time")


def _peaks(study, window) -> str:
    """What the report's Fmax and delta_crit are, and which runs' forces jitter."""
    text = ("Fmax and delta_crit: each run's first peak of the loading force"
            + (f", of its {window}-record moving mean (the shifted 4-contact runs' zeta0 is the peak of the "
               "records, as they ran)" if window > 1 else ", the largest record before it drops"))
    noisy = [r for r in study.runs if r.force_jitter > JITTER_WARNING]
    if noisy:
        worst = max(noisy, key=lambda r: r.force_jitter)
        text += (f". {len(noisy)} of {len(study.runs)} runs' loading force jitters by more than {JITTER_WARNING:.0%} "
                 f"from record to record before the peak (largest {worst.force_jitter:.1%}, case {worst.case} "
                 f"{math.degrees(worst.alpha):.0f} deg, replicate {worst.replicate}; column \"force jitter\"): the "
                 "contact solve had not converged there, and the largest record sits above the force by about as much"
                 + ("" if window > 1 else "; `--peak-window 3` takes the peaks from a 3-record mean"))
    return text + "."


def write_report(study, out, pictures=True, peak_window=1) -> pathlib.Path:
    """Write ``study.npz`` (``Study.save``: the report can be redrawn from it), the figures and
    ``report.md`` into ``out``; returns the report's path. ``pictures``: also one picture of
    each scene's runs in ``out/scenes`` (most of a redraw's time), linked from the claims.
    ``peak_window``: the figures, pictures and claims take each run's Fmax and delta_crit from
    its loading force's moving mean over that many records (``Study.with_peak_window``; 1: the
    records); ``study.npz`` keeps the runs as they ran."""
    out = pathlib.Path(out)
    shown = study.with_peak_window(peak_window)  # refuses a bad window before anything is written
    out.mkdir(parents=True, exist_ok=True)
    study.save(out / "study.npz")
    study = shown
    _mech(study, out / "mech.png")
    _mech2(study, out / "mech2.png")
    _mech3(study, out / "mech3.png")
    _pipi(study, out / "pipi.png")
    _four(study, out / "patterns_4pts.png", out / "forces_4points_cent.png")
    claims = evaluate_claims(study)
    groups = scene_groups(study)
    drawn = set()
    if pictures:
        (out / "scenes").mkdir(exist_ok=True)
        drawn = {key for key, runs in groups.items() if draw_scene(runs, out / "scenes" / f"{key}.png")}

    def links(number):
        keys = list(dict.fromkeys(scene_key(r) for r in claim_runs(study, number)))
        return " ".join(f"[{scene_label(groups[k][0])}](scenes/{k}.png)" for k in keys if k in drawn) or "-"

    lines = [
        "# Reproduction report", "",
        f"jaxcrush {__version__}; {study.cells} cells, {study.replicates} replicate(s), alpha sweep of case(s) "
        f"{' '.join(sorted({r.case for r in study.runs if r.kind == 'alpha'}))}, alphas "
        f"{np.round(np.degrees(study.alphas), 1).tolist()} deg, sizes {list(study.sizes)}; each run stops at 5 % "
        f"of its peak force or at {study.max_displacement:g} d of top displacement; {len(study.runs)} runs, "
        f"{_run_times(study)}; bond dashpots: "
        + (f"{study.bond_damping} in every run" if study.bond_damping else "each case's default")
        + ("; the solve's row coefficients in float32 (`Solver.coefficients`)" if study.coefficients == "float32"
           else "")
        + (f"; the stiffest cells' masses scaled for a {study.mass_scaling:g}x longer step (`Scene.mass_scaling`)"
           if study.mass_scaling != 1.0 else "")
        + "".join(f"; case {case}: {v['method']} {v['max_iter']} iterations per step, relaxation {v['relaxation']:g}"
                  for case, v in (study.solvers or {}).items()) + ".",
        f"Command: `{study.command}`" if study.command else "", "",
        _peaks(study, peak_window), "",
        "| # | claim of the paper | evidence | verdict | pictures of the runs judged |", "|---|---|---|---|---|",
    ]
    lines += [f"| {n} | {text} | {evidence} | **{verdict}** | {links(n)} |" for n, text, evidence, verdict in claims]
    lines += ["", "## Runs", "", "| kind | case | alpha deg | shift / zeta0 | N | replicate | Fmax | delta_crit "
              "| force jitter | pattern | percolation / delta_crit | how it ended | run s |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in study.runs:
        lines.append(f"| {r.kind} | {r.case} | {math.degrees(r.alpha):.1f} | {r.shift:g} | {r.n_cells} | "
                     f"{r.replicate} | {r.fmax:.4g} | {r.delta_crit:.3g} | {r.force_jitter:.1%} | {r.pattern} | "
                     f"{r.percolation / r.delta_crit:.2f} | {r.status} | {r.wall_time:.0f} |")
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in FIGURES), ""]
    if drawn:
        lines += ["## Scenes", "", "Each replicate: the cross-section seen along the axis at the first peak and at "
                  "the end (broken faces coloured by the top displacement at break, cells filled by part, "
                  "parts above 10 % of the mass in colour: `jc.parts`), and every wall's force with the broken "
                  "bonds.", ""]
        lines += [f"### {scene_label(runs[0])}\n\n![{k}](scenes/{k}.png)\n" for k, runs in groups.items() if k in drawn]
    elif pictures:
        lines += ["No scene pictures: this study was saved without the runs' break records.", ""]
    path = out / "report.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path
