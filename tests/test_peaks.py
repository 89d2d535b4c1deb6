"""Fmax robust to an unconverged solve: the loading force's jitter (``force_jitter``, the
warning above ``JITTER_WARNING``) and peaks of its moving mean (``Result.peak``,
``Study.with_peak_window``), against direct computations on synthetic and committed records."""

import math
import pathlib
import types
import warnings

import numpy as np
import pytest

import jaxcrush as jc
from jaxcrush._result import RECORD_FIELDS, force_jitter, moving_mean
from jaxcrush.cli import main
from jaxcrush.run.simulate import RunTracker
from jaxcrush.study.study import Study, first_peak, run_key

COMMITTED = pathlib.Path(__file__).parent.parent / "docs" / "reproduction"


def test_moving_mean_is_the_mean_of_the_records_in_reach():
    f = np.array([1.0, 4.0, 2.0, 8.0, 5.0, 7.0])
    expect = [np.mean(f[max(0, i - 2):i + 3]) for i in range(len(f))]
    np.testing.assert_allclose(moving_mean(f, 5), expect, rtol=1e-14)
    np.testing.assert_array_equal(moving_mean(f, 1), f)
    for bad in (0, 2, 1.5):
        with pytest.raises(ValueError, match="window"):
            moving_mean(f, bad)


def test_force_jitter_is_the_scatter_of_white_noise_and_zero_on_a_straight_rise():
    x = np.linspace(0.0, 1.0, 4001)
    rise = 2.0 * x
    assert force_jitter(x, rise, len(x) - 1) == pytest.approx(0.0, abs=1e-12)
    noise = np.random.default_rng(0).normal(0.0, 0.01, len(x))
    # s / Fmax with s = 0.01 and Fmax ~ 2; ~2800 records: the estimate's own scatter ~2 %.
    assert force_jitter(x, rise + noise, len(x) - 1) == pytest.approx(0.01 / (2.0 + noise[-1]), rel=0.06)
    # Only the records from 0.3 to 1 times the peak's displacement count.
    late = rise + np.where(x < 0.3, noise * 50, 0.0)
    assert force_jitter(x, late, len(x) - 1) == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(force_jitter(x[:2], rise[:2], 1))
    assert math.isnan(force_jitter(x, -rise, 0))


def _tracker_result(force, status=None):
    """A ``Result`` made by ``RunTracker`` from records of ``force [T]`` on the loading wall
    (``status``: the tracker's, None: its own)."""
    t = len(force)
    rec = {k: np.zeros(t) for k in RECORD_FIELDS}
    rec["top_displacement"] = np.linspace(1e-5, 1e-5 * t, t)
    rec["wall_normal_force"] = np.stack([force, force], axis=1)
    rec["wall_tangential_force"] = np.zeros((t, 2))
    rec["broken_count"] = np.zeros((t, 3), np.int32)
    tracker = RunTracker(0, jc.RunControl(), {"dt": 1.0, "dt_limit": 1.0})
    tracker.update(rec, -1, 0)
    tracker.status = status or tracker.status
    final = types.SimpleNamespace(bond_break_step=np.full(3, -1), bond_break_mode=np.full(3, -1),
                                  displacement=np.zeros((2, 3)), rotation=np.tile([1.0, 0, 0, 0], (2, 1)), step=t)
    scene = jc.Scene.diametral("A")
    return tracker.result(types.SimpleNamespace(n_cells=2, n_faces=3), scene, None, final,
                          {"dt": 1.0, "dt_limit": 1.0}, 1, 0.0, 0.0)


def test_a_jittering_loading_force_warns_and_its_moving_mean_finds_the_force():
    t = np.arange(200)
    smooth = np.minimum(t, 150) * 1e-3
    alternating = smooth * (1 + 0.1 * (-1) ** t)  # a period-2 jitter of 10 %, as unconverged case-B runs show
    with pytest.warns(jc.ForceJitterWarning, match=r"jitters by 1\d\.\d% of Fmax .* \(above 2%\).*max_iter=\.\.\.\), damp it with "
                                                  r"Scene\(contact_correction=0\.05\) .* or take Result\.peak\(window=3\)"):
        res = _tracker_result(alternating)
    assert 0.09 < res.force_jitter < 0.12  # 4 x 10 % / sqrt(6) of the rms force, over Fmax
    assert res.peak(1) == (res.fmax, res.delta_crit)
    assert res.fmax == pytest.approx(1.1 * 0.150, rel=1e-12)  # the largest record: 10 % high
    fmax3, delta3 = res.peak(3)
    assert fmax3 == pytest.approx(0.15 * (1 + 0.1 / 3), rel=1e-12)  # the 3-mean leaves a third of it
    assert delta3 == pytest.approx(res.top_displacement[151])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _tracker_result(smooth).force_jitter < 1e-12
        # A diverged run's status says what its force is.
        assert _tracker_result(alternating, "diverged: velocity not finite at step 9").force_jitter > 0.09


def test_a_converged_run_is_smooth_and_its_window_1_peak_is_fmax():
    with warnings.catch_warnings():
        warnings.simplefilter("error", jc.ForceJitterWarning)
        res = jc.simulate(jc.tessellate_cylinder(60, seed=7), jc.Scene.diametral("A"), max_displacement=2e-2,
                          stop_after_peak=0.5, progress=False)
    assert res.force_jitter < jc.JITTER_WARNING
    assert res.peak() == (res.fmax, res.delta_crit)
    f = res.wall_normal_force[:, 0]
    interior = np.convolve(f, np.ones(3) / 3, mode="valid")
    at = int(np.argmax(interior))
    assert 0 < at < len(interior) - 1
    assert res.peak(3) == (pytest.approx(interior[at], rel=1e-12), res.top_displacement[at + 1])


def test_a_study_with_a_peak_window_takes_its_peaks_from_the_moving_mean():
    # Fast: no run, the committed N = 500 study's records.
    study = Study.load(COMMITTED / "N500_AB" / "study.npz")
    assert study.with_peak_window(1) is study
    smoothed = study.with_peak_window(3)
    grains = {}
    for raw, r in zip(study.runs, smoothed.runs):
        f = raw.wall_normal_force[:, raw.wall_names.index("top")]
        mean = np.convolve(np.concatenate([[np.nan], f, [np.nan]]), np.ones(3) / 3, mode="valid")
        mean[0], mean[-1] = f[:2].mean(), f[-2:].mean()
        peak = first_peak(mean, raw.broken)
        assert r.fmax == pytest.approx(mean[peak], rel=1e-12), run_key(r)
        assert r.delta_crit == raw.top_displacement[peak] and r.peak == peak
        assert r.force_jitter == raw.force_jitter
        key = (r.n_cells, r.replicate)
        grains.setdefault(key, jc.tessellate_cylinder(*key[:1], seed=key[1]))
        at_peak = (raw.break_record >= 0) & (raw.break_record <= peak)
        np.testing.assert_array_equal(r.peak_broken_xy, grains[key].face_centroid[at_peak][:, :2])
        np.testing.assert_array_equal(r.wall_normal_force, raw.wall_normal_force)
    with pytest.raises(ValueError, match="window must be odd"):
        study.with_peak_window(2)
    bare = study.replace_runs([study.runs[0].__class__(**{**vars(study.runs[0]), "break_record": None})])
    with pytest.raises(ValueError, match="needs every run's break records"):
        bare.with_peak_window(3)


def test_reproduce_redraws_with_a_peak_window_and_keeps_the_study_as_run(tmp_path, capsys):
    committed = COMMITTED / "N500_AB" / "study.npz"
    assert main(["reproduce", "--study", str(committed), "--out", str(tmp_path), "--no-pictures",
                 "--peak-window", "3"]) == 0
    report = (tmp_path / "report.md").read_text()
    assert "of its 3-record moving mean" in report and "| force jitter |" in report
    # 1 of the 33 runs (case B, 0 deg, replicate 2) jitters by 2.07 %.
    assert "1 of 33 runs' loading force jitters by more than 2%" in report
    again = Study.load(tmp_path / "study.npz")
    assert [r.fmax for r in again.runs] == [r.fmax for r in Study.load(committed).runs]
    assert main(["reproduce", "--study", str(committed), "--out", str(tmp_path / "bad"), "--peak-window", "4"]) == 2
    assert "window must be odd (a centred mean), got 4" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
