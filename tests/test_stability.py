"""Stiff and extreme cases at a small size (the full-size rows: benchmarks/stability.py):
each runs with finite values and bounded energy, or is refused before it starts."""

import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "benchmarks"))
from stability import cases, run_case  # noqa: E402

CASES = cases()


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_extreme_case_is_stable_or_refused(name):
    row = run_case(60, *CASES[name], steps=200)
    if "refused" in name:
        assert "above the explicit stability limit" in row["refused"] and "by a factor 2" in row["refused"]
        return
    assert "refused" not in row, row.get("refused")
    assert row["finite"] and not row["status"].startswith("diverged"), row["status"]
    assert row["steps"] >= 200
    # Bounded: the walls' work is the only source of energy, except that the paper's point
    # forces are not conservative (their couples about a pair: up to ~3x the work goes into
    # elastic energy here, benchmarks/RESULTS.md); a blow-up exceeds any such bound.
    assert row["work"] > 0
    assert row["kinetic_max"] + row["elastic_max"] < 10 * row["work"]
    if "everything breaks" in name:
        assert row["broken"] == row["bonds"]
    if "no breakage" in name:
        assert row["broken"] == 0
