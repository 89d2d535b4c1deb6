"""The loading force's jitter over a saved study's runs, and what a peak window changes.

For each ``study.npz`` given: per case, the runs' force jitter (``RunSummary.force_jitter``: the
records' scatter before the first peak, relative to the force there), how many exceed
``jaxcrush.JITTER_WARNING``, the change of each run's Fmax and delta_crit when they are taken
from the ``--window``-record moving mean (``Study.with_peak_window``), the claims whose evidence
moves with it and those whose verdict changes. No run: the saved records only.

    python benchmarks/study_peaks.py docs/reproduction/N2000/study.npz docs/reproduction/N500_AB/study.npz
"""

from __future__ import annotations

import argparse

import numpy as np

import jaxcrush as jc
from jaxcrush.study.claims import evaluate_claims


def _stats(values) -> str:
    v = 100 * np.asarray(values)
    return f"{np.median(v):+.2f} % (from {v.min():+.2f} to {v.max():+.2f} %)"


def report(path: str, window: int) -> list[str]:
    study = jc.Study.load(path)
    smoothed = study.with_peak_window(window)
    lines = [f"{path}: {len(study.runs)} runs at N = {study.cells}; peak window {window} records", "",
             f"| case | runs | force jitter: median | largest | above {jc.JITTER_WARNING:.0%} | Fmax change: median "
             "(range) | delta_crit change: median (range) |", "|---|---|---|---|---|---|---|"]
    for case in sorted({r.case for r in study.runs}):
        pairs = [(a, b) for a, b in zip(study.runs, smoothed.runs) if a.case == case]
        jitter = np.array([a.force_jitter for a, _ in pairs])
        lines.append(f"| {case} | {len(pairs)} | {np.nanmedian(jitter):.2%} | {np.nanmax(jitter):.2%} | "
                     f"{int(np.sum(jitter > jc.JITTER_WARNING))} | {_stats([b.fmax / a.fmax - 1 for a, b in pairs])} | "
                     f"{_stats([b.delta_crit / a.delta_crit - 1 for a, b in pairs])} |")
    claims = list(zip(evaluate_claims(study), evaluate_claims(smoothed)))
    moved = [n for (n, _, e1, _), (_, _, e2, _) in claims if e1 != e2]
    lines += ["", f"Claims whose evidence moves with the window: {moved or 'none'}; verdicts that change:"]
    lines += [f"- claim {n}: {v1} -> {v2}; {e1} -> {e2}" for (n, _, e1, v1), (_, _, e2, v2) in claims if v1 != v2]
    return lines + [""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("studies", nargs="+", help="study.npz files (Study.save)")
    ap.add_argument("--window", type=int, default=3, help="records in the moving mean (odd)")
    args = ap.parse_args()
    for path in args.studies:
        print("\n".join(report(path, args.window)))


if __name__ == "__main__":
    main()
