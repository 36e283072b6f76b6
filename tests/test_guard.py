"""The trainer's numbers do not move: fixed-seed short runs log what `tests/data/guard_numbers.json`
recorded (see `tests/guard.py` for the runs and the command that wrote the file)."""
import json
import math
import os

import pytest

from tests import guard

# metrics the reference file holds under another definition, not compared: mean_option_length is
# the mean length of the options that ended in the interval (the file: interval steps / ends)
NEW_MEANING = {"mean_option_length"}
# the demo preset's 2x256 nets are wide enough that the CPU's matrix products block their sums by
# the cache sizes the machine reports, so another x86 CPU sums in another order: its numbers agree
# to ~2e-5 at the first update and the last bits grow over the intervals (3e-3 in the entropy
# estimate by the last one, on an AMD EPYC against the reference's machine). The small-net runs
# are bit-equal across machines and keep the tight tolerance; any change to the program moves the
# numbers far more than either.
REL_TOL = {"demo_mountain_car": 1e-2}
REF = json.load(open(os.path.join(os.path.dirname(__file__), "data", "guard_numbers.json")))


@pytest.mark.parametrize("name", sorted(guard.RUNS))
def test_fixed_seed_run_logs_the_recorded_numbers(name):
    ref = {r["env_steps"]: r for r in REF[name]}
    rows = guard.run(name)
    # every interval that updates is logged, at the same env step; the ones before the buffer
    # holds min_replay rows (no update: nothing to compare but the env's) may be absent
    assert [r["env_steps"] for r in rows if r["updates"]] == [s for s, r in ref.items() if r["updates"]]
    for row in rows:
        want = ref[row["env_steps"]]
        assert set(want) - NEW_MEANING <= set(row), row["env_steps"]
        for k, w in want.items():
            if k in NEW_MEANING:
                continue
            v = row[k]
            same = (math.isnan(v) and math.isnan(w)) if isinstance(v, float) and math.isnan(w) else v == w
            assert same or math.isclose(v, w, rel_tol=REL_TOL.get(name, 2e-5), abs_tol=1e-6), (row["env_steps"], k, v, w)
