"""Property-based: generated values of every kind for the run-control, solver and time-step
arguments are either accepted, exactly when they are in range, or refused with a ValueError
that names the argument, before any work (no tessellation, model or compilation is made)."""

import math
import numbers

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxcrush as jc
from jaxcrush.model.prepare import check_dt, check_dt_safety

VALUES = st.one_of(
    st.none(), st.booleans(), st.text(max_size=3), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.floats(min_value=-2.0, max_value=3.0),
    st.lists(st.floats(0, 1), max_size=2), st.just(np.float32(0.5)), st.just(np.int64(3)), st.just(np.array([1.0])),
    st.sampled_from(["float32", "float64", "float16", "auto", "native", "xla", "cuda", "all", "closing", "some"]),
)


def _real(x):
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)


def _integer(x, minimum):
    return isinstance(x, numbers.Integral) and not isinstance(x, bool) and x >= minimum


RUN_CONTROL = {
    "max_displacement": lambda x: _real(x) and x > 0,
    "stop_after_peak": lambda x: x is None or (_real(x) and 0 < x < 1),
    "record_interval": lambda x: _real(x) and x > 0,
    "records_per_chunk": lambda x: _integer(x, 1),
    "max_steps": lambda x: x is None or _integer(x, 1),
}
SOLVER = {
    "max_iter": lambda x: _integer(x, 1),
    "tol": lambda x: _real(x) and x >= 0,
    "relaxation": lambda x: x is None or (_real(x) and 0 < x < 2),
    "spectral_radius": lambda x: _real(x) and 0 < x < 1,
    "delay": lambda x: _integer(x, 0),
    "kernel": lambda x: isinstance(x, str) and x in ("auto", "native", "xla"),
    "coefficients": lambda x: isinstance(x, str) and x in ("float64", "float32"),
    "wall_multiplicity": lambda x: isinstance(x, str) and x in ("all", "closing"),
}


def _accepted_iff_valid(build, name, value, valid):
    try:
        build()
    except ValueError as error:
        assert not valid, f"{name}={value!r} is in range but was refused: {error}"
        assert name in str(error), f"the refusal of {name}={value!r} does not name it: {error}"
    else:
        assert valid, f"{name}={value!r} is out of range but was accepted"


@settings(max_examples=300, deadline=None)
@given(name=st.sampled_from(sorted(RUN_CONTROL)), value=VALUES)
def test_run_control_accepts_exactly_the_valid_values(name, value):
    _accepted_iff_valid(lambda: jc.RunControl(**{name: value}), name, value, RUN_CONTROL[name](value))


# APGD above its stable step (4/3) is accepted with a warning (tested in test_scenes.py).
@pytest.mark.filterwarnings("ignore:APGD with relaxation")
@settings(max_examples=300, deadline=None)
@given(name=st.sampled_from(sorted(SOLVER)), value=VALUES)
def test_solver_accepts_exactly_the_valid_values(name, value):
    _accepted_iff_valid(lambda: jc.Solver(**{name: value}), name, value, SOLVER[name](value))


@settings(max_examples=200, deadline=None)
@given(value=VALUES)
def test_time_step_arguments_accept_exactly_the_valid_values(value):
    _accepted_iff_valid(lambda: check_dt(value), "dt", value, value is None or (_real(value) and value > 0))
    _accepted_iff_valid(lambda: check_dt_safety(value), "dt_safety", value, _real(value) and 0 < value <= 1)


@pytest.fixture(scope="module")
def grain():
    return jc.tessellate_cylinder(10, seed=0)


@settings(max_examples=40, deadline=None)
@given(name=st.sampled_from(sorted(RUN_CONTROL)), value=VALUES)
def test_simulate_refuses_bad_run_control_before_any_work(grain, name, value):
    if RUN_CONTROL[name](value):
        return  # a valid value starts a run: the cases above cover acceptance
    import jaxcrush.run.simulate as simulate_module

    def no_work(*args, **kwargs):
        raise AssertionError("a model was prepared before the bad argument was refused")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(simulate_module, "prepare", no_work)
        with pytest.raises(ValueError, match=name):
            jc.simulate(grain, jc.Scene.diametral("A"), **{name: value}, progress=False)


# The command line: generated option values that are out of range (or not numbers at all) exit
# with status 2, a message naming the option, and nothing written (in-range values are the
# run tests' business: a run per example would take minutes).
CLI_TEXT = st.one_of(st.integers(-10**7, 10**7).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                     st.text(max_size=4))
CLI_OPTIONS = {
    # option: (the names a refusal may give it, whether a value is in range; every cell count
    # >= 2 counts as in range: a large one is refused by the memory estimate, not here)
    "--cells": (("cells",), lambda v: _parses(int, v) and int(v) >= 2),
    "--seed": (("seed",), lambda v: _parses(int, v) and int(v) >= 0),
    "--max-displacement": (("max-displacement", "max_displacement"),
                           lambda v: _parses(float, v) and math.isfinite(float(v)) and float(v) > 0),
    "--case": (("case",), lambda v: v in ("A", "B")),
    "--dtype": (("dtype",), lambda v: v in ("float32", "float64")),
}


def _parses(kind, text):
    try:
        kind(text)
    except ValueError:
        return False
    return True


@settings(max_examples=150, deadline=None)
@given(option=st.sampled_from(sorted(CLI_OPTIONS)), value=CLI_TEXT, command=st.sampled_from(["run", "info"]))
def test_the_command_line_refuses_bad_values_before_any_work(tmp_path_factory, option, value, command):
    import contextlib
    import io

    from hypothesis import assume

    from jaxcrush.cli import main

    names, valid = CLI_OPTIONS[option]
    assume(not valid(value) and (command == "run" or option in ("--cells", "--max-displacement")))
    out = tmp_path_factory.mktemp("cli") / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main([command, f"{option}={value}"] + (["--out", str(out), "--quiet"] if command == "run" else []))
        except SystemExit as stop:  # argparse's own refusals
            code = stop.code
    assert code == 2, f"{command} {option} {value!r} gave exit {code}"
    assert any(name in err.getvalue() for name in names), err.getvalue()
    assert not out.exists()


@settings(max_examples=200, deadline=None)
@given(value=VALUES)
def test_mass_scaling_accepts_exactly_the_valid_values(value):
    _accepted_iff_valid(lambda: jc.Scene.diametral("A", mass_scaling=value), "mass_scaling", value,
                        _real(value) and 1 <= value <= jc.MASS_SCALING_MAX)
