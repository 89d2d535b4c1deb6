"""The notebooks run (at their small size) and their .ipynb files match the percent scripts."""

import json
import pathlib
import runpy

import pytest

NOTEBOOKS = pathlib.Path(__file__).parent.parent / "notebooks"
SCRIPTS = sorted(NOTEBOOKS.glob("[0-9][0-9]_*.py"))


def code_cells(script: str) -> list[str]:
    cells, current, kind = [], [], None
    for line in script.splitlines():
        if line.startswith("# %%"):
            if kind == "code":
                cells.append("\n".join(current).strip())
            current, kind = [], "markdown" if "[markdown]" in line else "code"
        else:
            current.append(line)
    if kind == "code":
        cells.append("\n".join(current).strip())
    return cells


def test_there_are_notebooks():
    assert [p.stem for p in SCRIPTS][:2] == ["01_quickstart", "02_alpha_sweep"]


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_notebook_is_paired(script):
    nb = json.loads(script.with_suffix(".ipynb").read_text())
    cells = ["".join(c["source"]).strip() for c in nb["cells"] if c["cell_type"] == "code"]
    assert cells == code_cells(script.read_text()), f"run: jupytext --sync {script.name}"


# The sensitivity notebook differentiates whole runs: the slow tier.
@pytest.mark.parametrize("script", [pytest.param(s, marks=pytest.mark.slow) if s.stem == "03_sensitivity" else s
                                    for s in SCRIPTS], ids=lambda p: p.stem)
def test_notebook_runs_small(script, tmp_path, monkeypatch):
    monkeypatch.setenv("JAXCRUSH_SMALL", "1")
    monkeypatch.chdir(tmp_path)
    runpy.run_path(str(script), run_name="__main__")
