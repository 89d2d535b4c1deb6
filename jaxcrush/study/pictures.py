"""Pictures of the study's scenes: the cross-section of each run with its broken faces and its
fragments, at the first peak and at the end, beside the force-displacement curves of every wall.

A ``RunSummary`` keeps the record in which each bond broke (``break_record``); the faces and
cells come from the run's tessellation, regenerated from ``(n_cells, replicate)`` as
``run_study`` built it (checked against the summary's bond count).
"""

from __future__ import annotations

import functools
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from scipy.spatial import ConvexHull  # noqa: E402

from .analysis import parts  # noqa: E402
from ..grain.tessellation import tessellate_cylinder  # noqa: E402

__all__ = ["scene_key", "scene_label", "scene_groups", "draw_scene"]

_FRAGMENT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive")


def scene_key(run) -> str:
    """The file stem of a run's scene: kind, case, alpha in degrees, shift (4 contacts), N."""
    key = f"{run.kind}_{run.case}_{math.degrees(run.alpha):04.1f}deg"
    if run.kind == "four":
        key += f"_shift{run.shift:g}"
    return f"{key}_N{run.n_cells}"


def scene_label(run) -> str:
    """A short name of a run's scene, e.g. "A 30 deg", "4 contacts, shift 1 zeta0", "A 0 deg, N = 100"."""
    if run.kind == "four":
        return f"4 contacts, shift {run.shift:g} zeta0"
    name = f"{run.case} {math.degrees(run.alpha):.0f} deg"
    return name + (f", N = {run.n_cells}" if run.kind == "size" else "")


def scene_groups(study) -> dict:
    """``{scene_key: [runs, by replicate]}`` in the study's run order."""
    groups = {}
    for r in study.runs:
        groups.setdefault(scene_key(r), []).append(r)
    return {k: sorted(v, key=lambda r: r.replicate) for k, v in groups.items()}


@functools.lru_cache(maxsize=8)
def _grain(n_cells: int, replicate: int):
    """The run's tessellation and, per cell, its outline seen along the axis ``[k, 2]``."""
    tess = tessellate_cylinder(n_cells, seed=replicate)
    outlines = []
    for c in range(tess.n_cells):
        xy = tess.cell_polygon_vertices(c)[:, :2]
        outlines.append(xy[ConvexHull(xy).vertices])
    return tess, outlines


def _panel(ax, tess, outlines, run, upto: int, top_displacement, title: str):
    """Cells filled by part (``analysis.parts``, the crack rules' reading), broken faces
    coloured by the top displacement at break."""
    broken = (run.break_record >= 0) & (run.break_record <= upto)
    frags = parts(tess, ~broken)
    # Parts are numbered by decreasing mass: the main ones (Fragments.main) come first.
    main = frags.main()
    colours = [_FRAGMENT_COLOURS[f % len(_FRAGMENT_COLOURS)] if f < main else "0.85" for f in frags.label]
    ax.add_collection(PolyCollection(outlines, facecolors=colours, edgecolors="none", alpha=0.18))
    faces = np.flatnonzero(broken)
    o = tess.face_vertex_offsets
    polys = [tess.face_vertices[o[i]:o[i + 1], :2] for i in faces]
    at_break = top_displacement[run.break_record[faces]]
    norm = plt.Normalize(0.0, float(top_displacement[-1]))
    # Faces containing the axis direction project to segments: their edges carry the colour.
    cols = plt.cm.viridis(norm(at_break))
    fill = cols.copy()
    fill[:, 3] = 0.45
    ax.add_collection(PolyCollection(polys, facecolors=fill, edgecolors=cols, linewidths=0.6))
    ax.set_xlim(-0.53, 0.53)
    ax.set_ylim(-0.53, 0.53)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{title}\n{len(faces)} broken, {main} part(s) > 10 %", fontsize=8)
    return plt.cm.ScalarMappable(norm=norm, cmap="viridis")


def draw_scene(runs, path) -> bool:
    """One row per replicate of a scene: the cross-section at the first peak and at the end
    (broken faces coloured by the top displacement at break, cells filled by part, the parts
    above 10 % of the mass in colour), then every wall's force and the broken
    bonds against the top displacement (a run that diverged says so, its force axis held at
    twice its first peak). Returns False (nothing written) for runs saved
    without ``break_record``."""
    if any(r.break_record is None for r in runs):
        return False
    fig, axes = plt.subplots(len(runs), 3, figsize=(11, 3.5 * len(runs)), squeeze=False, layout="constrained",
                             gridspec_kw=dict(width_ratios=(1, 1, 1.4)))
    for row, r in zip(axes, runs):
        tess, outlines = _grain(r.n_cells, r.replicate)
        if tess.n_faces != r.n_bonds:
            raise ValueError(f"the regenerated tessellation (N = {r.n_cells}, seed {r.replicate}) has "
                             f"{tess.n_faces} bonds, the run {r.n_bonds}: it was built by another version")
        peak = r.peak
        x = r.top_displacement
        _panel(row[0], tess, outlines, r, peak, x, f"rep {r.replicate}, peak {x[peak]:.2g} d")
        diverged = r.status.startswith("diverged")
        mappable = _panel(row[1], tess, outlines, r, len(x) - 1, x,
                          f"end {x[-1]:.2g} d ({r.pattern}{', DIVERGED' if diverged else ''})")
        fig.colorbar(mappable, ax=row[1], shrink=0.8).set_label("top displacement at break / d", fontsize=8)
        for i, name in enumerate(r.wall_names):
            row[2].plot(x, r.wall_normal_force[:, i], lw=1, label=name)
        row[2].axvline(x[peak], color="0.5", lw=0.8, ls=":")
        row[2].set_xlabel("top displacement / d", fontsize=8)
        row[2].set_ylabel("force / (k* d^2)", fontsize=8)
        row[2].ticklabel_format(style="sci", scilimits=(-3, 3))
        twin = row[2].twinx()
        twin.plot(x, r.broken, "k--", lw=0.8, label="broken")
        twin.set_ylabel("broken bonds", fontsize=8)
        row[2].legend(fontsize=7, loc="upper left")
        if diverged:
            # The blow-up's forces would flatten the curves: the axis shows the loading.
            row[2].set_ylim(0.0, 2.0 * r.fmax)
            row[2].set_title(r.status, fontsize=8, color="tab:red")
    r = runs[0]
    shift = f", shift {r.shift:g} zeta0" if r.kind == "four" else ""
    fig.suptitle(f"{r.kind} case {r.case}, alpha {math.degrees(r.alpha):.0f} deg{shift}, N = {r.n_cells}", fontsize=10)
    fig.savefig(path, dpi=72)
    plt.close(fig)
    return True
