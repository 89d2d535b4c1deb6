"""The paper's qualitative claims (docs/model.md section 5), each checked by number on a ``Study``.

Every check returns ``(evidence, verdict)`` with verdict "pass", "fail" or "not run" (the
study lacks the runs it needs). The thresholds are written next to each rule.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["CLAIMS", "evaluate_claims", "claim_runs", "lateral_imbalance"]


# alpha >= pi/6, with room for the round-off of degrees -> radians.
_SIX = math.pi / 6 - 1e-9


# The paper shows its crack patterns, their percolation and damage zone (its figure "pipi": "The
# force model used is case A (elastic)") and the lateral forces of three contacts (its figure
# of the forces at alpha = pi/6: "elastic interactions (case A)") for case A only: claims 2, 3,
# 6, 9 and 10 judge case-A runs; case B's patterns are shown in the report, not judged.
def _three_contacts_a(study):
    return [r for r in study.runs if r.kind == "alpha" and r.case == "A" and r.alpha >= _SIX]


def _mean(values):
    values = [v for v in values if np.isfinite(v)]
    return float(np.mean(values)) if values else float("nan")


def _verdict(ok):
    return "pass" if ok else "fail"


def _force_at(run, x):
    loading = run.wall_names.index("top")
    return float(np.interp(x, run.top_displacement, run.wall_normal_force[:, loading], right=np.nan))


def _quasi_brittle(study):
    # A peak, no break before 0.2 delta_crit, the force below 0.9 Fmax by 1.5 delta_crit.
    runs = study.select(kind="alpha", case="A", alpha=0.0)
    if not runs:
        return "no alpha = 0 run", "not run"
    first = [r.first_break / r.delta_crit for r in runs]
    drop = [_force_at(r, 1.5 * r.delta_crit) / r.fmax for r in runs]
    ok = all(f > 0.2 for f in first) and all(np.isfinite(d) and d < 0.9 for d in drop)
    return (f"first break at {min(first):.2f}-{max(first):.2f} delta_crit; F(1.5 delta_crit)/Fmax "
            f"{np.round(drop, 2).tolist()} (rule: > 0.2 and < 0.9)"), _verdict(ok)


def _diametral_crack(study):
    # Pattern "diametral"; the first breaks inside (|y| < 0.4 d) and near x = 0 (|x| < 0.15 d).
    runs = study.select(kind="alpha", case="A", alpha=0.0)
    if not runs:
        return "no case-A run at alpha = 0", "not run"
    patterns = [r.pattern for r in runs]
    inside = [np.mean((np.abs(r.first_break_xy[:, 1]) < 0.4) & (np.abs(r.first_break_xy[:, 0]) < 0.15))
              for r in runs if len(r.first_break_xy)]
    ok = patterns.count("diametral") > len(patterns) / 2 and _mean(inside) >= 0.5
    return (f"patterns {patterns}; first breaks inside and near x = 0: {100 * _mean(inside):.0f} % "
            "(rule: a majority diametral, >= 50 % inside)"), _verdict(ok)


def _peak_is_initiation(study):
    # Percolation later than the peak: between 1.1 and 3 delta_crit at alpha = 0; three
    # contacts (alpha >= pi/6): before 2 delta_crit.
    runs = study.select(kind="alpha", case="A", alpha=0.0)
    three = _three_contacts_a(study)
    if not runs:
        return "no case-A run at alpha = 0", "not run"
    ratio = [r.percolation / r.delta_crit for r in runs]
    ratio3 = [r.percolation / r.delta_crit for r in three]
    ok = all(np.isfinite(x) and 1.1 <= x <= 3.0 for x in ratio) and all(np.isfinite(x) and x <= 2.0 for x in ratio3)
    return (f"percolation / delta_crit at alpha = 0: {np.round(ratio, 2).tolist()}; three contacts: "
            f"{np.round(ratio3, 2).tolist()} (rule: in [1.1, 3], and <= 2)"), _verdict(ok)


def _case_b(study):
    # Case B: higher Fmax, F(1.5 delta_crit)/Fmax higher (slower decay), fewer broken bonds
    # (fraction) at 1.5 delta_crit.
    a, b = study.select(kind="alpha", case="A", alpha=0.0), study.select(kind="alpha", case="B", alpha=0.0)
    if not a or not b:
        return "needs alpha = 0 runs of both cases", "not run"

    def broken_at(r, x):
        return float(np.interp(x, r.top_displacement, r.broken, right=np.nan)) / r.n_bonds

    fa, fb = _mean([r.fmax for r in a]), _mean([r.fmax for r in b])
    da, db = (_mean([_force_at(r, 1.5 * r.delta_crit) / r.fmax for r in runs]) for runs in (a, b))
    ba, bb = (_mean([broken_at(r, 1.5 * r.delta_crit) for r in runs]) for runs in (a, b))
    ok = fb > fa and db > da and bb < ba
    return (f"Fmax A {fa:.4g}, B {fb:.4g}; F(1.5 delta_crit)/Fmax A {da:.2f}, B {db:.2f}; broken fraction "
            f"at 1.5 delta_crit A {ba:.3f}, B {bb:.3f}"), _verdict(ok)


def _convergence(study):
    runs = study.size_sweep()
    sizes = sorted({r.n_cells for r in runs})
    if len(sizes) < 3:
        return "needs a size sweep of >= 3 sizes (--sizes)", "not run"
    mean = [_mean([r.fmax for r in runs if r.n_cells == n]) for n in sizes]
    spread = [float(np.std([r.fmax for r in runs if r.n_cells == n])) for n in sizes]
    ok = abs(mean[-1] - mean[-2]) < abs(mean[1] - mean[0]) and (study.replicates < 2 or spread[-1] <= spread[0])
    return (f"Fmax mean by N {dict(zip(map(int, sizes), np.round(mean, 6).tolist()))}, spread {np.round(spread, 6).tolist()} "
            "(rule: the last change below the first, the spread not growing)"), _verdict(ok)


def _inverted_y(study):
    # alpha >= pi/6: pattern "inverted Y", first breaks in the upper half (y > 0).
    runs = _three_contacts_a(study)
    if not runs:
        return "no case-A run at alpha >= pi/6", "not run"
    patterns = [r.pattern for r in runs]
    upper = _mean([np.mean(r.first_break_xy[:, 1] > 0) for r in runs if len(r.first_break_xy)])
    ok = patterns.count("inverted Y") > len(patterns) / 2 and upper >= 0.5
    return f"patterns {patterns}; first breaks in the upper half {100 * upper:.0f} %", _verdict(ok)


def _alpha_trend(study):
    # Fmax grows with alpha (mean at the largest alpha above alpha = 0, and a positive rank
    # correlation) for both cases; B - A larger at the largest alpha than at the smallest.
    alphas = sorted({r.alpha for r in study.runs if r.kind == "alpha"})
    if len(alphas) < 2:
        return "needs >= 2 alphas", "not run"
    means = {c: [_mean([r.fmax for r in study.select(kind="alpha", case=c, alpha=a)]) for a in alphas]
             for c in ("A", "B")}
    ok = True
    for c, m in means.items():
        if np.all(np.isnan(m)):
            continue
        ok &= m[-1] > m[0] and np.corrcoef(np.argsort(np.argsort(m)), np.arange(len(m)))[0, 1] > 0.5
    gap = [b - a for a, b in zip(means["A"], means["B"])]
    ok &= bool(np.isnan(gap).all() or gap[-1] > gap[0])
    return (f"Fmax by alpha (deg {np.round(np.degrees(alphas), 1).tolist()}): A {np.round(means['A'], 6).tolist()}, "
            f"B {np.round(means['B'], 6).tolist()}"), _verdict(ok)


def _delta_flat(study):
    # Delta_crit varies little: (max - min) / mean of the alpha means below 50 % in case A,
    # and case B's variation below A's.
    alphas = sorted({r.alpha for r in study.runs if r.kind == "alpha"})
    if len(alphas) < 2:
        return "needs >= 2 alphas", "not run"
    var = {}
    for c in ("A", "B"):
        m = [_mean([r.delta_crit for r in study.select(kind="alpha", case=c, alpha=a)]) for a in alphas]
        var[c] = (np.nanmax(m) - np.nanmin(m)) / np.nanmean(m) if not np.all(np.isnan(m)) else float("nan")
    ok = var["A"] < 0.5 and (np.isnan(var["B"]) or var["B"] <= var["A"])
    return f"relative range of delta_crit over alpha: A {var['A']:.2f}, B {var['B']:.2f}", _verdict(ok)


def lateral_imbalance(wall_names, force, broken, top_displacement, first_break, delta_crit) -> tuple[float, float]:
    """Claim 9's measure of one three-contact run: the largest relative difference of the two
    lateral normal forces, |F_right - F_left| / mean, over the records before the first break
    (past 0.3 of the first break's top displacement: the start-up transient does not count),
    and over the records past 1.5 ``delta_crit``; NaN where a window holds no record.
    ``force [T, n_walls]`` (columns ``wall_names``), ``broken [T]``, ``top_displacement [T]``."""
    f = np.asarray(force)
    right, left = f[:, wall_names.index("right")], f[:, wall_names.index("left")]
    imbalance = np.abs(right - left) / np.maximum(0.5 * (right + left), 1e-300)
    top = np.asarray(top_displacement)
    pre = (np.asarray(broken) == 0) & (top > 0.3 * first_break)
    post = top > 1.5 * delta_crit
    return (float(np.max(imbalance[pre])) if pre.any() else float("nan"),
            float(np.max(imbalance[post])) if post.any() else float("nan"))


def _lateral_symmetry(study):
    # Before the first break the laterals carry equal forces (within 5 %); after the peak the
    # imbalance grows.
    runs = [r for r in study.runs if r.kind == "alpha" and r.case == "A" and r.alpha > 0]
    if not runs:
        return "no three-contact run of case A", "not run"
    pairs = [lateral_imbalance(r.wall_names, r.wall_normal_force, r.broken, r.top_displacement, r.first_break,
                               r.delta_crit) for r in runs]
    before = [b for b, _ in pairs if np.isfinite(b)]
    after = [a for _, a in pairs if np.isfinite(a)]
    ok = bool(before) and max(before) < 0.05 and (not after or _mean(after) > _mean(before))
    return (f"largest lateral imbalance before the first break {max(before, default=float('nan')):.3f}, "
            f"after 1.5 delta_crit {_mean(after):.3f} (rule: < 0.05, then larger)"), _verdict(ok)


def _damage_zone(study):
    runs = study.select(kind="alpha", case="A", alpha=0.0)
    widths = [r.damage_width for r in runs]
    if not runs or not np.isfinite(_mean(widths)):
        return "no split case-A run at alpha = 0", "not run"
    w = _mean(widths)
    return (f"damage-zone width {w:.3f} d at N = {study.cells} (rule: 0.15-0.45 d; independence of N "
            "above 5000 is not checked here)"), _verdict(0.15 <= w <= 0.45)


def _four_walls(r):
    """``(peak, top [T], bottom [T], lateral [T])`` of a 4-contact run: the record of its
    (first) peak and the normal forces, lateral = the larger of the two."""
    f = r.wall_normal_force
    peak = r.peak
    lateral = np.maximum(f[:, r.wall_names.index("right")], f[:, r.wall_names.index("left")])
    return peak, f[:, r.wall_names.index("top")], f[:, r.wall_names.index("bottom")], lateral


def _four_unshifted(study):
    runs = study.select(kind="four", shift=0.0)
    if not runs:
        return "no 4-contact run", "not run"
    ok, text = True, []
    for r in runs:
        peak, _, bottom, lateral = _four_walls(r)
        ok &= r.pattern != "diametral" and lateral[peak] > bottom[peak]
        text.append(f"{r.pattern}, lateral {lateral[peak]:.3g} vs bottom {bottom[peak]:.3g}")
    return "; ".join(text) + " (rule: not diametral, lateral > bottom at the peak)", _verdict(ok)


def _four_shifted(study):
    runs = study.select(kind="four", shift=1.0)
    if not runs:
        return "no shifted 4-contact run", "not run"
    ok, text = True, []
    for r in runs:
        peak, top, bottom, lateral = _four_walls(r)
        free = (lateral == 0) & (top > 0.2 * r.fmax)
        equal = bool(free.any()) and float(np.max(np.abs(top[free] - bottom[free]) / top[free])) < 0.05
        ok &= r.pattern == "diametral" and bottom[peak] > lateral[peak] and equal
        text.append(f"{r.pattern}, bottom {bottom[peak]:.3g} vs lateral {lateral[peak]:.3g}, top = bottom "
                    f"until the laterals touch: {equal}")
    return "; ".join(text), _verdict(ok)


def _three_contacts_fmax_at(study, alpha):
    """``(Fmax, which)``: case A's three-contact mean Fmax at ``alpha``, from that alpha's runs,
    else interpolated linearly between the nearest alphas run on either side (at the paper's
    alphas 45 deg lies halfway between 40 and 50: the nearest alone would be a tie), else the
    nearest alpha's; ``which`` says which. ``(nan, "")`` without three-contact runs."""
    alphas = sorted({r.alpha for r in study.runs if r.kind == "alpha" and r.case == "A" and r.alpha > 0})
    mean = {a: _mean([r.fmax for r in study.select(kind="alpha", case="A", alpha=a)]) for a in alphas}
    same = [a for a in alphas if math.isclose(a, alpha, abs_tol=1e-9)]
    if same:
        return mean[same[0]], f"alpha {math.degrees(same[0]):.0f} deg"
    below, above = [a for a in alphas if a < alpha], [a for a in alphas if a > alpha]
    if below and above:
        lo, hi = below[-1], above[0]
        w = (alpha - lo) / (hi - lo)
        return ((1 - w) * mean[lo] + w * mean[hi],
                f"alpha {math.degrees(alpha):.0f} deg, interpolated between {math.degrees(lo):.0f} and "
                f"{math.degrees(hi):.0f} deg")
    if alphas:
        nearest = min(alphas, key=lambda a: abs(a - alpha))
        return mean[nearest], f"alpha {math.degrees(nearest):.0f} deg, the nearest run"
    return float("nan"), ""


def _contacts_strength(study):
    # Fmax(2 contacts) < Fmax(3 contacts at the 4-contact alpha) < Fmax(4 contacts), case A.
    four = study.select(kind="four", shift=0.0)
    two = study.select(kind="alpha", case="A", alpha=0.0)
    if not four or not two:
        return "needs alpha = 0 and 4-contact runs", "not run"
    f2, f4 = _mean([r.fmax for r in two]), _mean([r.fmax for r in four])
    f3, which = _three_contacts_fmax_at(study, four[0].alpha)
    if which:
        return f"Fmax 2 contacts {f2:.4g}, 3 contacts ({which}) {f3:.4g}, 4 contacts {f4:.4g}", _verdict(f2 < f3 < f4)
    return f"Fmax 2 contacts {f2:.4g}, 4 contacts {f4:.4g}", _verdict(f2 < f4)


# Each claim: (number, text, check, the runs it judges: a predicate, for the report's pictures).
CLAIMS = (
    (1, "Quasi-brittle: a linear part, a peak, a gentle decay; no breaks at small displacement.", _quasi_brittle,
     lambda r: r.kind == "alpha" and r.case == "A" and r.alpha == 0),
    (2, "alpha = 0: a vertical (diametral) crack, initiated inside near x = 0.", _diametral_crack,
     lambda r: r.kind == "alpha" and r.case == "A" and r.alpha == 0),
    (3, "The force peak is crack initiation; percolation needs about twice delta_crit (three contacts: "
        "over before twice the peak displacement).", _peak_is_initiation,
     lambda r: r.kind == "alpha" and r.case == "A" and (r.alpha == 0 or r.alpha >= _SIX)),
    (4, "Case B: higher Fmax, slower post-peak decay, slower growth of broken bonds.", _case_b,
     lambda r: r.kind == "alpha" and r.alpha == 0),
    (5, "Fmax and delta_crit converge with N; the scatter shrinks.", _convergence,
     lambda r: r.kind == "size" or (r.kind == "alpha" and r.case == "A" and r.alpha == 0)),
    (6, "Three contacts: two cracks from the top contact to the lateral contacts (inverted Y), starting "
        "in the upper part.", _inverted_y, lambda r: r.kind == "alpha" and r.case == "A" and r.alpha >= _SIX),
    (7, "Fmax increases with alpha for both cases; the gap between B and A grows with alpha.", _alpha_trend,
     lambda r: r.kind == "alpha"),
    (8, "delta_crit varies little with alpha; case B reduces its variation.", _delta_flat,
     lambda r: r.kind == "alpha"),
    (9, "Before the first crack the two lateral contacts carry equal forces; the symmetry breaks with "
        "the crack.", _lateral_symmetry, lambda r: r.kind == "alpha" and r.case == "A" and r.alpha > 0),
    (10, "A damage zone about 0.3 d wide beside the main crack.", _damage_zone,
     lambda r: r.kind == "alpha" and r.case == "A" and r.alpha == 0),
    (11, "Four contacts touching from the start: no central crack; the lateral forces exceed the bottom "
         "force.", _four_unshifted, lambda r: r.kind == "four" and r.shift == 0),
    (12, "Four contacts with the laterals shifted by zeta0: a diametral crack; the bottom force exceeds "
         "the lateral ones; top and bottom forces equal until the laterals touch.", _four_shifted,
     lambda r: r.kind == "four" and r.shift == 1),
    (13, "The strength increases with the number of contacts.", _contacts_strength,
     lambda r: (r.kind == "alpha" and r.case == "A") or (r.kind == "four" and r.shift == 0)),
)


def evaluate_claims(study) -> list[tuple[int, str, str, str]]:
    """``[(number, claim, evidence, verdict)]`` for every claim."""
    return [(number, text, *check(study)) for number, text, check, _ in CLAIMS]


def claim_runs(study, number: int) -> list:
    """The runs that claim ``number`` judges (in the study's order)."""
    judged = {n: select for n, _, _, select in CLAIMS}[number]
    return [r for r in study.runs if judged(r)]
