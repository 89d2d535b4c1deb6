"""The notebooks run (at their small size) in a Jupyter kernel and show their figures, and
their .ipynb files match the percent scripts."""

import json
import pathlib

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


# The figures each notebook draws (one per plt.subplots / plt.figure).
FIGURES = {"01_quickstart": 2, "02_alpha_sweep": 1, "03_sensitivity": 2}


def test_every_notebook_counts_its_figures():
    assert sorted(FIGURES) == [p.stem for p in SCRIPTS]
    for script in SCRIPTS:
        text = script.read_text()
        assert text.count("plt.subplots(") + text.count("plt.figure(") == FIGURES[script.stem], script.name


# The sensitivity notebook differentiates whole runs: the slow tier.
@pytest.mark.parametrize("script", [pytest.param(s, marks=pytest.mark.slow) if s.stem == "03_sensitivity" else s
                                    for s in SCRIPTS], ids=lambda p: p.stem)
def test_notebook_runs_small_and_shows_its_figures(script, tmp_path, monkeypatch):
    """Executed as a user's Jupyter would (nbclient, a fresh kernel): no error, and every
    figure appears as an image output (a notebook that forced a non-interactive backend
    would show none)."""
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("JAXCRUSH_SMALL", "1")  # the kernel inherits the environment
    monkeypatch.delenv("MPLBACKEND", raising=False)
    nb = nbformat.read(script.with_suffix(".ipynb"), as_version=4)
    NotebookClient(nb, kernel_name="python3", timeout=900, resources={"metadata": {"path": str(tmp_path)}}).execute()
    images = sum("image/png" in out.get("data", {}) for cell in nb.cells if cell.cell_type == "code"
                 for out in cell.outputs)
    assert images == FIGURES[script.stem]
