"""The command line and TOML sweeps: config checking (fuzzed), a sweep stopped and resumed,
plot and export from the store."""

import json

import hypothesis.strategies as st
import numpy as np
import pytest
from hypothesis import given, settings

import jaxcrush as jc
from jaxcrush import cli
from jaxcrush.cli import main
from jaxcrush.study.config import SCHEMA, expand, parse_config
from jaxcrush.io.store import read_store
from jaxcrush.study.sweep import load_toml, run_sweep

SMALL = {"grain": {"cells": 24, "seed": [0, 1]}, "scene": {"kind": "three_contacts", "alpha_deg": [0.0, 30.0]},
         "run": {"max_displacement": 4e-4, "batch_size": 2, "records_per_chunk": 5}}


def test_unknown_keys_name_the_closest_valid_one():
    with pytest.raises(ValueError, match=r"unknown key params.sigma_nr \(did you mean 'sigma_n'\?\)"):
        parse_config({"params": {"sigma_nr": 1e-3}})
    with pytest.raises(ValueError, match=r"unknown section \[scnee\] \(did you mean 'scene'\?\)"):
        parse_config({"scnee": {}})
    with pytest.raises(ValueError, match=r"scene.kind must be one of .* got 'diametrl' \(did you mean 'diametral'\?\)"):
        parse_config({"scene": {"kind": "diametrl"}})
    with pytest.raises(ValueError, match="grain.cells must be an integer, got 2.5"):
        parse_config({"grain": {"cells": 2.5}})
    with pytest.raises(ValueError, match="run.max_displacement takes one value, not a list"):
        parse_config({"run": {"max_displacement": [1e-3, 2e-3]}})
    with pytest.raises(ValueError, match=r"scene at .*alpha_deg=95.*alpha must lie in \[0, pi/2\)"):
        parse_config({"scene": {"kind": "three_contacts", "alpha_deg": [0.0, 95.0]}})
    with pytest.raises(ValueError, match="Params.sigma_n must be finite and > 0, got -1"):
        parse_config({"params": {"sigma_n": -1.0}})


def test_grid_order_and_labels():
    specs = expand(parse_config(SMALL))
    assert [(s.label["alpha_deg"], s.seed) for s in specs] == [(0.0, 0), (0.0, 1), (30.0, 0), (30.0, 1)]
    assert [s.key for s in specs] == ["m00000", "m00001", "m00002", "m00003"]
    assert specs[2].scene.walls[1].normal[0] == pytest.approx(-0.5)
    shifted = expand(parse_config({"scene": {"kind": "four_contacts", "alpha_deg": 45.0, "gap": [0.1, 1.0],
                                             "gap_unit": "zeta0"}}))
    assert [[(w.gap, w.gap_unit) for w in s.scene.walls[2:]] for s in shifted] == [[(0.1, "zeta0")] * 2,
                                                                                    [(1.0, "zeta0")] * 2]
    with pytest.raises(ValueError, match=r"gap_unit must be one of \('d', 'zeta0'\), got 'D'"):
        parse_config({"scene": {"kind": "four_contacts", "alpha_deg": 45.0, "gap": 1.0, "gap_unit": "D"}})


_values = st.one_of(st.none(), st.booleans(), st.integers(-5, 400), st.floats(allow_nan=True),
                    st.text(max_size=12), st.lists(st.integers(-5, 60), max_size=3))
_keys = st.sampled_from([k for keys in SCHEMA.values() for k in keys] + ["bogus", "seeds", "alpha"])
_sections = st.sampled_from(list(SCHEMA) + ["grian", "output"])


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(_sections, st.dictionaries(_keys, _values, max_size=4), max_size=4))
def test_fuzzed_configs_are_accepted_or_refused_with_a_value_error(raw):
    try:
        cfg = parse_config(raw)
    except ValueError as err:
        assert str(err)
        return
    assert expand(cfg)


@pytest.mark.slow
def test_sweep_interrupted_then_resumed(tmp_path):
    cfg = parse_config(SMALL)
    out = tmp_path / "s.h5"
    lines = []

    def stop_after_first(line):
        lines.append(line)
        if line.startswith("  m00000"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(cfg, out, progress=False, log=stop_after_first)
    assert read_store(out, members=False)[1] == ["m00000"]
    # Stored just before the stop: its batch's checkpoint stays, stale (the resumed sweep's
    # batches leave it out), and goes with the folder once the sweep has run every member.
    checkpoints = tmp_path / "s.h5.checkpoints"
    assert len(list(checkpoints.iterdir())) == 1
    with pytest.raises(ValueError, match="exists; pass --resume"):
        run_sweep(cfg, out, progress=False, log=lambda _: None)
    other = parse_config({**SMALL, "grain": {"cells": 25, "seed": [0, 1]}})
    with pytest.raises(ValueError, match="another configuration"):
        run_sweep(other, out, resume=True, progress=False, log=lambda _: None)
    assert run_sweep(cfg, out, resume=True, progress=False, log=lambda _: None) == ["m00001", "m00002", "m00003"]
    assert not checkpoints.exists()
    attrs, members = read_store(out)
    assert attrs["config"] == json.loads(json.dumps(cfg)) and len(members) == 4
    assert members["m00003"].label == {"cells": 24, "alpha_deg": 30.0, "seed": 1}


@pytest.mark.slow
def test_sweep_in_worker_processes_interrupted(tmp_path):
    # Ctrl-C in the parent (here: raised by its log) stops the workers; what the parent
    # stored stays, and no worker outlives the sweep.
    import multiprocessing

    cfg = parse_config(SMALL)
    out = tmp_path / "s.h5"

    def stop_after_first(line):
        if line.startswith("  m0000"):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(cfg, out, progress=False, log=stop_after_first, processes=2)
    assert len(read_store(out, members=False)[1]) == 1
    assert multiprocessing.active_children() == []


def test_cli_sweep_plot_export(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text('[grain]\ncells = 24\nseed = [0, 1]\n[run]\nmax_displacement = 4e-4\n')
    assert main(["sweep", "s.toml", "--out", "s.h5", "--quiet"]) == 0
    assert main(["plot", "s.h5", "--out", "p"]) == 0
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == [
        "m00000_broken_bonds.png", "m00000_force_displacement.png",
        "m00001_broken_bonds.png", "m00001_force_displacement.png"]
    assert main(["export", "s.h5", "--member", "m00001", "--frames", "3", "--out", "e"]) == 0
    pvd = (tmp_path / "e" / "m00001_crack.pvd").read_text()
    assert pvd.count("<DataSet") == 3
    import meshio

    last = meshio.read(tmp_path / "e" / "m00001_crack_0002.vtu")
    broken = np.concatenate(last.cell_data["broken"])
    _, members = read_store("s.h5")
    n_broken = (members["m00001"].final["bond_break_step"] >= 0).sum()
    assert broken.sum() == n_broken
    # The same series as one XDMF file pair: three times, the last with every broken bond.
    assert main(["export", "s.h5", "--member", "m00001", "--frames", "3", "--format", "xdmf", "--out", "x"]) == 0
    from _xdmf_reader import read_xdmf

    series = read_xdmf(tmp_path / "x" / "m00001_crack.xdmf")
    assert len(series) == 3 and series[-1][3]["broken"].sum() == n_broken
    assert [t for t, *_ in series] == sorted(t for t, *_ in series)
    [(_, _, cells, _)] = read_xdmf(tmp_path / "x" / "m00001_cells.xdmf")
    assert len(cells) == 24
    (tmp_path / "bad.toml").write_text("[grain]\ncels = 24\n")
    assert main(["sweep", "bad.toml"]) == 2
    assert main(["sweep", "s.toml", "--out", "t.h5", "--processes", "0"]) == 2
    assert main(["sweep", "s.toml", "--out", "t.h5", "--processes", "2", "--devices", "2"]) == 2
    assert not (tmp_path / "t.h5").exists()
    assert not (tmp_path / "sweep.h5").exists()
    assert main(["plot", "s.h5", "--member", "m9"]) == 2
    with pytest.raises(ValueError, match="no such configuration file"):
        load_toml(tmp_path / "missing.toml")


def test_version_and_defaults_in_the_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"jaxcrush {jc.__version__}"
    for command in ("run", "info", "export"):
        with pytest.raises(SystemExit):
            main([command, "--help"] if command != "export" else [command, "x.h5", "--help"])
        assert "(default: " in capsys.readouterr().out


@pytest.mark.parametrize("argv, match", [
    (["info", "--max-displacement", "-1"], "max_displacement must be a finite number > 0"),
    (["info", "--max-displacement", "nan"], "max_displacement must be a finite number > 0"),
    (["run", "--max-displacement", "0"], "max_displacement must be a finite number > 0"),
    (["export", "missing.h5", "--frames", "0"], "--frames must be an integer >= 1"),
])
def test_bad_options_are_refused_before_any_work(tmp_path, capsys, argv, match):
    assert main(argv + (["--out", str(tmp_path / "out")] if argv[0] != "info" else [])) == 2
    captured = capsys.readouterr()
    assert match in captured.err and "tessellated" not in captured.out
    assert not (tmp_path / "out").exists()


def test_ctrl_c_before_the_first_chunk_ends_cleanly(tmp_path, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "simulate", interrupted)
    assert main(["run", "--cells", "20", "--quiet", "--out", str(tmp_path)]) == 130
    assert "interrupted before any result was complete" in capsys.readouterr().err
    assert not (tmp_path / "results.h5").exists()
