"""The reproduction pipeline at a tiny size: the machinery (runs, verdicts, figures, report),
not the physics (that needs N in the thousands: docs/reproduction/)."""

import dataclasses
import json
import math
import pathlib
import re
import types

import numpy as np
import pytest

from jaxcrush import RunControl
from jaxcrush.study.claims import CLAIMS, evaluate_claims
from jaxcrush.cli import main
from jaxcrush.study.pictures import scene_groups
from jaxcrush.study.report import FIGURES, write_report
from jaxcrush.study.study import PARTIAL_STUDY, Study, run_key, run_study, study_solvers


@pytest.fixture(scope="module")
def study():
    return run_study(40, 1, alphas=(0.0, math.pi / 3), sizes=(20, 25, 30), log=lambda *_: None,
                     max_displacement=4e-3)


@pytest.mark.slow
def test_study_runs_every_scene(study):
    kinds = [(r.kind, r.case, round(math.degrees(r.alpha)), r.shift) for r in study.runs]
    for case in ("A", "B"):
        assert ("alpha", case, 0, 0.0) in kinds and ("alpha", case, 60, 0.0) in kinds
    assert {("four", "A", 45, s) for s in (0.0, 1.0, 0.1)} <= set(kinds)
    assert sorted(r.n_cells for r in study.select(kind="size")) == [20, 25, 30]
    shifted = study.select(kind="four", shift=1.0)[0]
    # Shifted by zeta0: the laterals carry nothing at first.
    lateral = shifted.wall_normal_force[:, [shifted.wall_names.index("right"), shifted.wall_names.index("left")]]
    early = shifted.top_displacement < 0.5 * study.select(kind="four", shift=0.0)[0].delta_crit
    assert np.all(lateral[early] == 0)
    for r in study.runs:
        assert np.isfinite(r.fmax) and r.fmax > 0


@pytest.mark.slow
def test_every_claim_gets_a_verdict_with_evidence(study):
    claims = evaluate_claims(study)
    assert [c[0] for c in claims] == list(range(1, len(CLAIMS) + 1)) == list(range(1, 14))
    for number, text, evidence, verdict in claims:
        assert verdict in ("pass", "fail", "not run") and evidence, (number, evidence)
        assert "np." not in evidence, evidence  # plain numbers, not numpy reprs
    # Everything this study ran is judged (only N-independence above 5000 is out of reach).
    assert all(c[3] != "not run" for c in claims), [c for c in claims if c[3] == "not run"]


@pytest.mark.slow
def test_reproduce_command_writes_report_and_figures(tmp_path, capsys):
    out = tmp_path / "rep"
    # One process: the worker-process default of the command line is tested with sweep
    # (tests/test_cli.py); here it would only compile every program twice.
    assert main(["reproduce", "--cells", "20", "--replicates", "1", "--alphas", "0", "--cases", "A", "--processes", "1",
                 "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert report.count("| **") == 13 and "alpha sweep of case(s) A," in report
    verdicts = {int(line.split("|")[1]): line.rsplit("**", 2)[1] for line in report.splitlines() if line.startswith("| ") and "| **" in line}
    # No size sweep asked, no case B run: claims 5 and 4 not run.
    assert verdicts[5] == verdicts[4] == "not run"
    # A resumed study's wall time is its last part's; the runs' own times are summed beside it.
    runs = Study.load(out / "study.npz").runs
    assert len(runs) > 1 and f"their run times summing to {sum(r.wall_time for r in runs):.0f} s," in report
    for name in FIGURES:
        assert (out / name).stat().st_size > 1000


@pytest.mark.slow
def test_saved_study_loads_back_and_redraws_the_same_report(study, tmp_path):
    study.command = "jaxcrush reproduce --cells 40"
    first = write_report(study, tmp_path / "a")
    back = Study.load(tmp_path / "a" / "study.npz")
    assert back.command == study.command and (back.cells, back.alphas, back.sizes) == (study.cells, study.alphas, study.sizes)
    for a, b in zip(study.runs, back.runs):
        for field in dataclasses.fields(a):
            x, y = getattr(a, field.name), getattr(b, field.name)
            assert np.array_equal(x, y, equal_nan=np.asarray(x).dtype.kind == "f"), field.name
    assert main(["reproduce", "--study", str(tmp_path / "a" / "study.npz"), "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "report.md").read_text() == first.read_text()
    (tmp_path / "bad.npz").write_bytes(b"not a study")
    with pytest.raises(ValueError, match="bad.npz"):
        Study.load(tmp_path / "bad.npz")


@pytest.mark.slow
def test_size_sweep_takes_the_study_N_from_the_alpha_sweep(study):
    sizes = sorted(r.n_cells for r in study.size_sweep())
    assert sizes == [20, 25, 30, 40]
    assert study.size_sweep()[-1] is study.select(kind="alpha", case="A", alpha=0.0)[0]


@pytest.mark.parametrize("kwargs, match", [
    (dict(cells=5, replicates=1), "cells must be an integer >= 20"),
    (dict(cells=40, replicates=0), "replicates must be an integer >= 1"),
    (dict(cells=40, replicates=1, alphas=(2.0,)), r"alphas must be a non-empty list in \[0, pi/2\)"),
    (dict(cells=40, replicates=1, sizes=(3,)), "sizes must be integers >= 20"),
    (dict(cells=40, replicates=1, cases=()), r"cases must be a non-empty list of distinct cases"),
    (dict(cells=40, replicates=1, cases=("A", "C")), r"cases must be .* got \['A', 'C'\]"),
    (dict(cells=40, replicates=1, batch_size=0), "batch_size must be None or an integer >= 1, got 0"),
    (dict(cells=40, replicates=1, max_displacement=-1e-3), "max_displacement must be .*got -0.001"),
    (dict(cells=40, replicates=1, bond_damping="semi"), r"bond_damping must be None .* got 'semi'"),
    (dict(cells=40, replicates=1, coefficients="float16"), r"coefficients must be one of .* got 'float16'"),
    (dict(cells=40, replicates=1, mass_scaling=0.5), r"mass_scaling must be a number in \[1, 4\] .* got 0.5"),
])
def test_bad_study_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_study(log=lambda *_: None, **kwargs)


@pytest.mark.parametrize("folder, passes", [(".", 7), ("N1000", 7), ("N500_AB", 7),
                                            pytest.param("sizes", 5, marks=pytest.mark.slow),
                                            pytest.param("N2000", 7, marks=pytest.mark.slow)])
def test_the_committed_study_redraws_its_committed_verdicts(tmp_path, folder, passes):
    # Fast: no run, the claims and the report from the saved studies of docs/reproduction/
    # (the scenes' pictures, which these verdicts do not read: test_break_records_match_...).
    committed = pathlib.Path(__file__).parent.parent / "docs" / "reproduction" / folder
    assert main(["reproduce", "--study", str(committed / "study.npz"), "--out", str(tmp_path), "--no-pictures"]) == 0
    assert not (tmp_path / "scenes").exists()

    def verdicts(path):
        return re.findall(r"^\| (\d+) \|.*\| \*\*(pass|fail|not run)\*\* \|", path.read_text(), re.M)

    assert len(verdicts(tmp_path / "report.md")) == 13
    assert verdicts(tmp_path / "report.md") == verdicts(committed / "report.md")
    assert [verdict for *_, verdict in evaluate_claims(Study.load(committed / "study.npz"))].count("pass") == passes


@pytest.mark.slow
def test_break_records_match_the_broken_curve_and_draw_every_scene(study, tmp_path):
    # The break record of every bond is the moment of the curves: at each record the bonds
    # broken by then are the curve's count (one moment, two sources).
    for r in study.runs:
        counts = [int(np.sum((r.break_record >= 0) & (r.break_record <= i))) for i in range(len(r.broken))]
        assert counts == list(r.broken), (r.kind, r.case, r.alpha)
    write_report(study, tmp_path)
    report = (tmp_path / "report.md").read_text()
    groups = scene_groups(study)
    assert len(groups) == len({(r.kind, r.case, r.alpha, r.shift, r.n_cells) for r in study.runs})
    for key in groups:
        assert (tmp_path / "scenes" / f"{key}.png").stat().st_size > 10_000
        assert f"(scenes/{key}.png)" in report
    # Claim 12 links its one scene (4 contacts shifted by zeta0).
    row = next(line for line in report.splitlines() if line.startswith("| 12 |"))
    assert row.count("(scenes/") == 1 and "shift1_" in row


def test_a_study_saved_without_break_records_reports_without_pictures(tmp_path):
    # Studies saved before break records were kept load (the field absent) and report
    # without pictures.
    committed = Study.load(pathlib.Path(__file__).parent.parent / "docs" / "reproduction" / "study.npz")
    old = dataclasses.replace(committed, runs=[dataclasses.replace(r, break_record=None) for r in committed.runs])
    old.save(tmp_path / "old.npz")
    with np.load(tmp_path / "old.npz") as data:
        assert not any(k.endswith("/break_record") for k in data.files)
    old = Study.load(tmp_path / "old.npz")
    assert all(r.break_record is None for r in old.runs)
    write_report(old, tmp_path)
    assert "No scene pictures" in (tmp_path / "report.md").read_text()
    assert not any((tmp_path / "scenes").iterdir())


@pytest.mark.slow
def test_a_study_given_its_finished_runs_runs_only_the_rest_and_ends_the_same(study):
    # What `reproduce --resume` does after an interruption: the kept runs are not run again,
    # the others (here the shifted 4-contact runs, whose zeta0 comes from a kept run, and one
    # size run) are, and the study is the one an uninterrupted call gives.
    missing = [r for r in study.runs if (r.kind == "four" and r.shift > 0) or (r.kind == "size" and r.n_cells == 25)]
    kept = [r for r in study.runs if all(r is not m for m in missing)]
    ran = []
    again = run_study(40, 1, alphas=(0.0, math.pi / 3), sizes=(20, 25, 30), log=lambda *_: None,
                      max_displacement=4e-3, previous=kept, on_summary=ran.append)
    assert sorted(map(run_key, ran)) == sorted(map(run_key, missing))
    assert [run_key(r) for r in again.runs] == [run_key(r) for r in study.runs]
    for a, b in zip(study.runs, again.runs):
        assert a.fmax == b.fmax and np.array_equal(a.wall_normal_force, b.wall_normal_force), run_key(a)


@pytest.mark.slow
def test_an_interrupted_reproduce_resumes_from_its_partial_study(tmp_path, monkeypatch, capsys):
    import jaxcrush.study.study as study_module

    out = tmp_path / "rep"
    args = ["reproduce", "--cells", "20", "--replicates", "1", "--alphas", "0", "--cases", "A", "--processes", "1",
            "--out", str(out)]
    summarise, calls = study_module.summarise, []

    def interrupted(*a, **k):  # Ctrl-C while the third of the four runs finishes
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return summarise(*a, **k)

    monkeypatch.setattr(study_module, "summarise", interrupted)
    assert main(args) == 130
    assert "rerun the same command with --resume" in capsys.readouterr().err
    partial = Study.load(out / PARTIAL_STUDY)
    assert len(partial.runs) == 2 and not (out / "report.md").exists()
    # The third run had ended: its batch's checkpoint holds it, and the resumed study takes it
    # from there without running it again.
    assert len(list((out / "checkpoints").iterdir())) == 1
    monkeypatch.setattr(study_module, "summarise", summarise)
    assert main(args) == 2  # without --resume the partial study is not overwritten
    assert "pass --resume" in capsys.readouterr().err
    assert len(Study.load(out / PARTIAL_STUDY).runs) == 2
    assert main(args + ["--resume"]) == 0
    assert not (out / PARTIAL_STUDY).exists() and (out / "report.md").exists()
    assert not (out / "checkpoints").exists()
    final = Study.load(out / "study.npz")
    assert len(final.runs) == 4 and len(calls) == 3  # the resumed part ran with the real summarise
    for a in partial.runs:
        b = next(r for r in final.runs if run_key(r) == run_key(a))
        assert a.fmax == b.fmax and np.array_equal(a.wall_normal_force, b.wall_normal_force)


def test_resume_refuses_a_partial_study_of_other_arguments_before_running(tmp_path, capsys):
    # Fast: the refusal comes before any tessellation or run.
    out = tmp_path / "rep"
    out.mkdir()
    Study(cells=20, replicates=2, alphas=(0.0,), sizes=(), runs=[], wall_time=1.0, cases=("A",)).save(out / PARTIAL_STUDY)
    args = ["reproduce", "--cells", "20", "--replicates", "1", "--alphas", "0", "--cases", "A", "--out", str(out)]
    assert main(args + ["--resume"]) == 2
    err = capsys.readouterr().err
    assert "was written for another study" in err and "'replicates': 2" in err and "'replicates': 1" in err
    assert main(args) == 2
    assert "holds an interrupted study; pass --resume" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [PARTIAL_STUDY]


def test_resume_refuses_a_partial_study_run_to_another_cap(tmp_path, capsys):
    # Fast: the cap decides the runs that reach it, so a partial study run to another cap is
    # not resumed; a study saved before the cap was kept loads with the default it ran with.
    out = tmp_path / "rep"
    out.mkdir()
    Study(cells=20, replicates=1, alphas=(0.0,), sizes=(), runs=[], wall_time=1.0, cases=("A",),
          max_displacement=1.2e-2).save(out / PARTIAL_STUDY)
    assert Study.load(out / PARTIAL_STUDY).max_displacement == 1.2e-2
    args = ["reproduce", "--cells", "20", "--replicates", "1", "--alphas", "0", "--cases", "A", "--out", str(out),
            "--resume"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "'max_displacement': 0.012" in err and f"'max_displacement': {RunControl.max_displacement}" in err
    assert main(args + ["--max-displacement", "-1"]) == 2
    assert "max_displacement must be" in capsys.readouterr().err
    with np.load(out / PARTIAL_STUDY) as data:
        meta = json.loads(str(data["meta"]))
    del meta["max_displacement"], meta["bond_damping"], meta["coefficients"]
    np.savez(tmp_path / "old.npz", meta=np.array(json.dumps(meta)))
    old = Study.load(tmp_path / "old.npz")
    assert old.max_displacement == RunControl.max_displacement and old.bond_damping is None
    assert old.coefficients == "float64" and old.solvers is None


def test_resume_runs_the_rest_with_the_solvers_of_the_partial_study(tmp_path, capsys, monkeypatch):
    # Fast: run_study and the report are replaced by recorders. A study keeps each case's
    # solver settings (the defaults it ran with), so a partial study from before a default
    # changed is resumed with its own solvers, not the new default: one solver per case.
    import jaxcrush as jc
    import jaxcrush._scene as scene_module
    from jaxcrush.study import report as report_module
    from jaxcrush.study import study as study_module

    solvers = study_solvers(("B",), None, "float64")
    assert sorted(solvers) == ["A", "B"]  # case A: the four-contact runs
    for case in "AB":
        assert jc.Solver(**solvers[case]) == jc.default_solver(case)
    out = tmp_path / "rep"
    out.mkdir()
    Study(cells=20, replicates=1, alphas=(0.0,), sizes=(), runs=[], wall_time=1.0, cases=("B",),
          solvers=solvers).save(out / PARTIAL_STUDY)
    assert Study.load(out / PARTIAL_STUDY).solvers == solvers
    before = solvers["B"]["max_iter"]
    monkeypatch.setitem(scene_module.DEFAULT_SOLVERS, ("B", "implicit"), {"max_iter": 3 * before})
    seen = {}

    def recording_study(*args, **kwargs):
        seen.update(kwargs)
        return Study(cells=20, replicates=1, alphas=(0.0,), sizes=(), runs=[], wall_time=0.0, cases=("B",),
                     solvers=kwargs["solvers"])

    monkeypatch.setattr(study_module, "run_study", recording_study)
    monkeypatch.setattr(report_module, "write_report", lambda study, out, **_: pathlib.Path(out) / "report.md")
    args = ["reproduce", "--cells", "20", "--replicates", "1", "--alphas", "0", "--cases", "B", "--out", str(out)]
    assert main(args + ["--resume"]) == 0
    printed = capsys.readouterr().out
    assert seen["solvers"] == solvers and seen["solvers"]["B"]["max_iter"] == before
    assert "take the solvers of those kept" in printed and f"'max_iter': {3 * before}," in printed
    # A partial study that recorded no solvers (written before they were kept) is refused.
    Study(cells=20, replicates=1, alphas=(0.0,), sizes=(), runs=[], wall_time=1.0, cases=("B",)).save(out / PARTIAL_STUDY)
    seen.clear()
    assert main(args + ["--resume"]) == 2
    assert "was written for another study" in capsys.readouterr().err and not seen


def test_run_study_takes_the_solvers_it_is_given(monkeypatch):
    # Fast: the ensemble is replaced by one that records its members and runs nothing.
    from jaxcrush.study import study as study_module

    seen = []

    def ensemble(members, on_result, **_):
        seen.extend(members)
        for i in range(len(members)):
            on_result(i, types.SimpleNamespace(wall_time=0.0))

    monkeypatch.setattr(study_module, "simulate_ensemble", ensemble)
    monkeypatch.setattr(study_module, "summarise", lambda tess, res, kind, case, alpha, rep, shift: types.SimpleNamespace(
        kind=kind, replicate=rep, fmax=1.0, delta_crit=1e-3, pattern="-"))
    solvers = study_solvers(("B",), None, "float64")
    solvers["A"] = dict(solvers["A"], max_iter=7)
    study = run_study(20, 1, alphas=(0.0,), cases=("B",), log=lambda *_: None, solvers=solvers)
    assert study.solvers == solvers
    assert {m.scene.case: m.scene.solver.max_iter for m in seen} == {"A": 7, "B": solvers["B"]["max_iter"]}
    for bad, match in [({"B": solvers["B"]}, "map each of the study's cases"),
                       (dict(solvers, A=dict(solvers["A"], max_iter=0)), "max_iter"),
                       (dict(solvers, A=dict(solvers["A"], speed=1)), "speed"),
                       (dict(solvers, B=dict(solvers["B"], coefficients="float32")), "coefficients 'float32'")]:
        with pytest.raises((ValueError, TypeError), match=match):
            run_study(20, 1, alphas=(0.0,), cases=("B",), log=lambda *_: None, solvers=bad)
    assert len(seen) == 4  # the alpha run, the four-contact run and its two shifted ones: none of the refused


def test_resume_refuses_a_partial_study_of_other_bond_damping(tmp_path, capsys):
    # Fast: the dashpots decide every run, so they are part of the study's configuration.
    out = tmp_path / "rep"
    out.mkdir()
    Study(cells=20, replicates=1, alphas=(0.0,), sizes=(), runs=[], wall_time=1.0, cases=("B",),
          bond_damping="implicit").save(out / PARTIAL_STUDY)
    assert Study.load(out / PARTIAL_STUDY).bond_damping == "implicit"
    args = ["reproduce", "--cells", "20", "--replicates", "1", "--alphas", "0", "--cases", "B", "--out", str(out),
            "--resume"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "'bond_damping': 'implicit'" in err and "'bond_damping': None" in err
    with pytest.raises(SystemExit) as refused:
        main(args + ["--bond-damping", "semi"])
    assert refused.value.code == 2 and "invalid choice: 'semi'" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [PARTIAL_STUDY]


@pytest.fixture
def recorded_members(monkeypatch):
    """The members ``run_study`` hands to its ensemble, which is replaced by one that records
    them and runs nothing (each run summarised by a stand-in): fast checks of the scenes."""
    from jaxcrush.study import study as study_module

    seen = []

    def ensemble(members, on_result, **_):
        seen.extend(members)
        for i in range(len(members)):
            on_result(i, types.SimpleNamespace(wall_time=0.0))

    def summarise(tess, res, kind, case, alpha, rep, shift):
        return types.SimpleNamespace(kind=kind, replicate=rep, fmax=1.0, delta_crit=1e-3, pattern="-")

    monkeypatch.setattr(study_module, "simulate_ensemble", ensemble)
    monkeypatch.setattr(study_module, "summarise", summarise)
    return seen


def test_a_study_with_float32_coefficients_sets_them_in_every_scene(recorded_members, tmp_path, capsys):
    import jaxcrush as jc

    seen = recorded_members
    study = run_study(20, 1, alphas=(0.0, 0.5), cases=("A", "B"), log=lambda *_: None, coefficients="float32")
    assert study.coefficients == "float32"
    assert study.solvers == study_solvers(("A", "B"), None, "float32")
    assert len(seen) == 7  # 2 alphas x 2 cases, the four-contact run and its two shifted ones
    for m in seen:
        assert m.scene.solver == jc.default_solver(m.scene.case, coefficients="float32"), m.label
    # The coefficients are part of the study's configuration: a partial study of the other
    # precision is not resumed.
    out = tmp_path / "rep"
    out.mkdir()
    Study(cells=20, replicates=1, alphas=(0.0,), sizes=(), runs=[], wall_time=1.0, cases=("B",),
          coefficients="float32").save(out / PARTIAL_STUDY)
    assert Study.load(out / PARTIAL_STUDY).coefficients == "float32"
    assert main(["reproduce", "--cells", "20", "--replicates", "1", "--alphas", "0", "--cases", "B", "--out", str(out),
                 "--resume"]) == 2
    assert "'coefficients': 'float32'" in capsys.readouterr().err


def test_a_study_with_mass_scaling_sets_it_in_every_scene(recorded_members, tmp_path, capsys):
    seen = recorded_members
    study = run_study(20, 1, alphas=(0.0, 0.5), cases=("A", "B"), log=lambda *_: None, mass_scaling=2)
    assert study.mass_scaling == 2.0 and len(seen) == 7
    assert all(m.scene.mass_scaling == 2.0 for m in seen)
    # It is part of the study's configuration, kept by save and load: a partial study with
    # another scaling is not resumed, and a bad value is refused before the partial is read.
    out = tmp_path / "rep"
    out.mkdir()
    Study(cells=20, replicates=1, alphas=(0.0,), sizes=(), runs=[], wall_time=1.0, cases=("B",),
          mass_scaling=2.0).save(out / PARTIAL_STUDY)
    assert Study.load(out / PARTIAL_STUDY).mass_scaling == 2.0
    args = ["reproduce", "--cells", "20", "--replicates", "1", "--alphas", "0", "--cases", "B", "--out", str(out),
            "--resume"]
    assert main(args) == 2
    assert "'mass_scaling': 2.0" in capsys.readouterr().err
    assert main(args + ["--mass-scaling", "9"]) == 2
    assert "mass_scaling must be a number in [1, 4]" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [PARTIAL_STUDY]


@pytest.mark.slow
def test_a_study_with_implicit_dashpots_runs_them_in_every_run(tmp_path):
    import jaxcrush as jc

    study = run_study(20, 1, alphas=(0.0,), cases=("B",), log=lambda *_: None, max_displacement=2e-3,
                      bond_damping="implicit", processes=1)
    assert study.bond_damping == "implicit"
    run = study.select(kind="alpha", case="B")[0]
    tess = jc.tessellate_cylinder(20, seed=0)
    for damping, same in (("implicit", True), ("explicit", False)):
        alone = jc.simulate(tess, jc.Scene.diametral("B", bond_damping=damping), max_displacement=2e-3,
                            stop_after_peak=0.05, progress=False)
        # The same run up to round-off (an ensemble member compiles apart from a single run).
        close = alone.wall_normal_force.shape == run.wall_normal_force.shape and np.allclose(
            alone.wall_normal_force, run.wall_normal_force, rtol=1e-9, atol=1e-12 * run.fmax)
        assert close == same, damping
    path = write_report(study, tmp_path)
    text = path.read_text()
    assert "bond dashpots: implicit in every run;" in text
    assert f"case B: apgd {jc.default_solver('B').max_iter} iterations per step, relaxation 1." in text


def test_the_pattern_claims_judge_case_a_runs_only():
    # Fast: no run. The paper shows its patterns, percolation, damage zone and three-contact
    # lateral forces for case A only (docs/model.md section 5): claims 2, 3, 6, 9 and 10 give the
    # same verdicts and evidence without the case-B runs, and are not run on case B alone;
    # claim 4 needs both cases.
    committed = Study.load(pathlib.Path(__file__).parent.parent / "docs" / "reproduction" / "N500_AB" / "study.npz")
    pattern_claims = (2, 3, 6, 9, 10)
    both = {n: (evidence, verdict) for n, _, evidence, verdict in evaluate_claims(committed)}
    only_a = committed.replace_runs([r for r in committed.runs if r.case == "A"])
    only_b = committed.replace_runs([r for r in committed.runs if r.case == "B"])
    a = {n: (evidence, verdict) for n, _, evidence, verdict in evaluate_claims(only_a)}
    b = {n: verdict for n, _, _, verdict in evaluate_claims(only_b)}
    assert any(r.case == "B" and r.pattern == "intact" for r in committed.runs)
    for n in pattern_claims:
        assert a[n] == both[n], n
        assert b[n] == "not run", n
    assert both[4][1] != "not run" and a[4][1] == b[4] == "not run"


def test_reanalysis_recomputes_the_crack_measures_from_the_break_records():
    # Fast: no run. A study's crack measures are derived from its break records: blanked, they
    # come back (the committed study was analysed with today's rules); runs without break
    # records keep theirs.
    committed = Study.load(pathlib.Path(__file__).parent.parent / "docs" / "reproduction" / "study.npz")
    runs = [r for r in committed.runs if r.n_cells <= 200]
    blank = committed.replace_runs([dataclasses.replace(r, pattern="?", percolation=-1.0, damage_width=-1.0)
                                    for r in runs] + [dataclasses.replace(runs[0], pattern="?", break_record=None)])
    again = blank.reanalysed()
    for a, b in zip(again.runs, runs):
        assert a.pattern == b.pattern, run_key(b)
        np.testing.assert_array_equal([a.percolation, a.damage_width], [b.percolation, b.damage_width])
    assert again.runs[-1].pattern == "?"


def test_claim_13_takes_the_three_contact_strength_at_the_four_contact_alpha():
    # Fast: no run. The committed N = 500 study's runs relabelled: three-contact case-A runs at
    # 40 and 50 deg (the paper's alphas, equally near the four contacts' 45 deg) with known
    # Fmax, so the rule's value is a hand calculation.
    committed = Study.load(pathlib.Path(__file__).parent.parent / "docs" / "reproduction" / "study.npz")
    two = committed.select(kind="alpha", case="A", alpha=0.0)
    four = committed.select(kind="four", shift=0.0)
    three = committed.select(kind="alpha", case="A", alpha=committed.alphas[1])[0]
    assert math.isclose(four[0].alpha, math.radians(45))

    def claim_13(fmax_by_alpha):
        runs = [dataclasses.replace(three, alpha=math.radians(a), fmax=f) for a, f in fmax_by_alpha.items()]
        (evidence, verdict), = [(e, v) for n, _, e, v in evaluate_claims(committed.replace_runs(two + four + runs))
                                if n == 13]
        return evidence, verdict

    f2, f4 = np.mean([r.fmax for r in two]), np.mean([r.fmax for r in four])
    # Halfway: the mean of 40 and 50 deg, below the four contacts' although 50 deg alone is above.
    evidence, verdict = claim_13({40: 0.9 * f4, 50: 1.05 * f4})
    assert f2 < 0.975 * f4
    assert f"(alpha 45 deg, interpolated between 40 and 50 deg) {0.975 * f4:.4g}" in evidence and verdict == "pass"
    # A quarter of the way from 35 to 75 deg.
    evidence, _ = claim_13({35: 2 * f2, 75: 6 * f2})
    assert f"interpolated between 35 and 75 deg) {3 * f2:.4g}" in evidence, evidence
    # An alpha run at 45 deg itself, and only one side run.
    assert "(alpha 45 deg) " in claim_13({45: 1.5 * f2, 60: 9 * f2})[0]
    evidence, verdict = claim_13({60: 2 * f4})
    assert f"(alpha 60 deg, the nearest run) {2 * f4:.4g}" in evidence and verdict == "fail"
