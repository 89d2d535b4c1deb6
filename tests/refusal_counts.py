"""Counts for issue 28's closing note: the generated values of ``test_refusals.py`` (1500
draws over the run-control, solver and time-step arguments), classified as accepted and in
range, refused naming the argument, refused unclearly (another exception, or a message without
the name), accepted out of range, refused in range.

    PYTHONPATH=$PWD python tests/refusal_counts.py
"""

import pathlib
import sys
import warnings

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import test_refusals as cases  # noqa: E402

import jaxcrush as jc  # noqa: E402
from jaxcrush.model.prepare import check_dt, check_dt_safety  # noqa: E402

COUNTS = dict(tried=0, accepted_in_range=0, refused_by_name=0, refused_unclearly=0, accepted_out_of_range=0,
              refused_in_range=0)


def classify(build, name, valid):
    COUNTS["tried"] += 1
    try:
        build()
    except ValueError as error:
        key = "refused_in_range" if valid else ("refused_by_name" if name in str(error) else "refused_unclearly")
    except Exception:  # noqa: BLE001 - any other exception is an unclear refusal
        key = "refused_unclearly"
    else:
        key = "accepted_in_range" if valid else "accepted_out_of_range"
    COUNTS[key] += 1


@settings(max_examples=1500, deadline=None, suppress_health_check=list(HealthCheck))
@given(group=st.sampled_from(["run control", "solver", "dt", "dt_safety"]), index=st.integers(0, 4),
       value=cases.VALUES)
def draw(group, index, value):
    if group == "run control":
        name = sorted(cases.RUN_CONTROL)[index]
        classify(lambda: jc.RunControl(**{name: value}), name, cases.RUN_CONTROL[name](value))
    elif group == "solver":
        name = sorted(cases.SOLVER)[index]
        classify(lambda: jc.Solver(**{name: value}), name, cases.SOLVER[name](value))
    elif group == "dt":
        classify(lambda: check_dt(value), "dt", value is None or (cases._real(value) and value > 0))
    else:
        classify(lambda: check_dt_safety(value), "dt_safety", cases._real(value) and 0 < value <= 1)


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    draw()
    print(COUNTS)
