"""Fixed-seed short runs whose logged metrics must not move when the trainer is reorganised.

`tests/data/guard_numbers.json` holds the rows these runs logged on the CPU; `tests/test_guard.py`
reruns them and compares by env step. Regenerate (only for a change meant to move the numbers), or say how close a tree comes to it:

    PYTHONPATH=$PWD python -m tests.guard tests/data/guard_numbers.json
    PYTHONPATH=$PWD python -m tests.guard --compare tests/data/guard_numbers.json

Each run logs every iteration (log_every = num_envs) or every few, with min_replay chosen so that
the buffer fills at a logging boundary, so the rows compare one to one whether the buffer is
filled inside the training program (a readiness cond) or by a fill-up scan before it.
"""
from __future__ import annotations

import json
import sys

import tests.conftest  # noqa: F401 (registers the test envs)
from tests.conftest import tiny

# name -> the `tiny` / `make_config` overrides of the run
RUNS = {
    # serial: 8 envs, 4 updates an iteration, the buffer ready at iteration 8 (64 rows)
    "diayn_serial": dict(env="test_point_goal", utd=0.5, total_steps=128, log_every=8, min_replay=64),
    # updates beside the env step: ready one iteration later
    "diayn_overlap": dict(env="test_point_goal", utd=0.5, total_steps=128, log_every=8, min_replay=64,
                          schedule="overlap"),
    # one update every 2nd iteration, 2 iterations a chunk, the buffer ready at iteration 9 (72 rows)
    "diayn_every_2nd": dict(env="test_point_goal", utd=0.0625, total_steps=192, log_every=16,
                            min_replay=72),
    # VIC: learned prior, options of 5 steps, the discriminator paid at option ends
    "vic": dict(env="test_point_goal", algo="vic", utd=0.5, option_length=5, total_steps=128,
                log_every=8, min_replay=64),
    # the env's physics substeps inside the update loop (9 updates, 4 substeps)
    "diayn_interleave": dict(env="test_substep_point", utd=1.125, total_steps=128, log_every=8,
                             min_replay=64, schedule="interleave"),
    # the `demo` preset's sizes (32 envs, 256-wide nets, batch 256, 4 updates an iteration) on
    # MountainCar, 20 iterations a chunk, the buffer full after 2 chunks
    "demo_mountain_car": dict(preset="demo", env="mountain_car", total_steps=32 * 80, log_every=32 * 20,
                              min_replay=32 * 41),
}


def config(name):
    kw = dict(RUNS[name])
    if kw.pop("preset", None) == "demo":
        from jaxskills.train.config import make_config

        env = kw.pop("env")
        return make_config("demo", env, **kw)
    return tiny(**kw)


def run(name) -> list:
    """The run's logged rows without the timing fields."""
    from jaxskills.train.loop import train

    rows = train(config(name), quiet=True, evaluate=False)[2]
    drop = ("time", "steps_per_sec", "updates_per_sec")
    return [{k: v for k, v in r.items() if k not in drop} for r in rows]


def compare(path):
    """Per run: how many of the logged values equal the file's bit for bit, and the largest
    relative difference of the others."""
    import math

    ref = json.load(open(path))
    for name in RUNS:
        want = {r["env_steps"]: r for r in ref[name]}
        rows, n, same, worst, new = run(name), 0, 0, 0.0, set()
        for row in rows:
            for k, v in row.items():
                if k not in want.get(row["env_steps"], {}):  # a metric (or row) the file predates
                    new.add(k)
                    continue
                w = want[row["env_steps"]][k]
                if isinstance(v, float):
                    n += 1
                    if v == w or (math.isnan(v) and math.isnan(w)):
                        same += 1
                    else:
                        worst = max(worst, abs(v - w) / max(abs(w), 1e-12))
        print(f"{name}: {len(rows)} rows, {same}/{n} values bit-equal, worst relative difference {worst:.2e}"
              + (f"; not in the file: {', '.join(sorted(new))}" if new else ""))


if __name__ == "__main__":
    if sys.argv[1] == "--compare":
        compare(sys.argv[2])
        sys.exit()
    out = {name: run(name) for name in RUNS}
    with open(sys.argv[1], "w") as f:
        json.dump(out, f, indent=0)
