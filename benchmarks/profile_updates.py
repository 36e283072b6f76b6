"""Where a training iteration's time goes, by subtraction (docs/PERFORMANCE.md §4).

    python -m benchmarks.profile_updates --env halfcheetah --backend spring --num-envs 50 --utd 0.24

Times ms per iteration with `U = utd × num_envs` updates and with 1 update (→ the env step,
insert and bookkeeping E, and one update), and the same with `--algo sac` (no discriminator),
all in one process. Prints one line per run and the split.
"""
from __future__ import annotations

from benchmarks.common import add_config_args, hidden_of

import argparse

from benchmarks.steps_per_sec import add_field_args, bench_config, field_overrides, measure, with_fields


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(p, num_envs=50, utd=0.24, episode_length=100)
    p.add_argument("--iters-per-chunk", type=int, default=40)
    add_field_args(p)
    a = p.parse_args(argv)
    fields = field_overrides(a)
    if fields.get("schedule", "serial") != "serial":
        p.error("--schedule: only serial; the others run the env step beside the updates, so the split into their costs would not hold")
    h = hidden_of(a)
    n, u = a.num_envs, round(a.utd * a.num_envs)
    ms = {}
    for algo, utd in ((a.algo, a.utd), (a.algo, 1.0 / n), ("sac", a.utd)):
        cfg = bench_config(a.env, a.backend, algo, n, a.num_skills, a.batch_size, utd, h, a.episode_length,
                           a.iters_per_chunk, min_replay=max(a.batch_size, 8192))
        r = measure(with_fields(cfg, fields), chunks=3, sac_pass=a.sac_pass)
        ms[algo, utd] = 1000 * n / r["env_steps_per_sec"]
        print(f"{algo} {round(utd * n)} updates/iter: {r['env_steps_per_sec']:,.0f} env steps/s, "
              f"{ms[algo, utd]:.2f} ms/iter", flush=True)
    upd = (ms[a.algo, a.utd] - ms[a.algo, 1.0 / n]) / (u - 1)
    env = ms[a.algo, 1.0 / n] - upd
    sac = (ms["sac", a.utd] - env) / u
    print(f"env step + insert + bookkeeping ≈ {env:.2f} ms/iter; one {a.algo} update ≈ {upd:.2f} ms; "
          f"one SAC-only update ≈ {sac:.2f} ms; the objective's part ≈ {upd - sac:.2f} ms")


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
