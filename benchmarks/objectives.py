"""Env steps/s of the fused training step per objective, side by side in one process: DIAYN,
METRA, LSD and DADS (or any --algos) at the same env, sizes and machine, each with its ratio to
the first (DIAYN).

    python -m benchmarks.objectives --env halfcheetah --backend spring --num-envs 32 --batch-size 256 \\
        --utd 0.125 --hidden 256,256 --num-skills 10 --json objectives.json

Each objective trains as `--algo NAME` does (its own defaults: METRA and LSD tune α, DADS draws
--dads-alternatives skills per reward) with the sizes given here, discrete skills, and without
observation normalisation (measured once before training, not part of the step). The timed
program is the training interval a run compiles past min_replay (`steps_per_sec.measure`'s).
Every objective is built, filled, compiled and warmed up first; then --chunks rounds time one
interval of each in turn, so a machine whose speed drifts (a shared CPU) moves every objective
of a round alike. Each row's rate is its median over the rounds, and the ratio is taken per round
and its median reported. Prints a table and one JSON object (also written to --json PATH).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

from benchmarks.common import add_config_args, emit, hidden_of

ALGOS = ("diayn", "metra", "lsd", "dads")


def parse_algos(text: str) -> list:
    """--algos as a list of known algorithms; one line naming the unknown ones."""
    from jaxskills.objectives.registry import algo_names

    algos = [a.strip() for a in text.split(",") if a.strip()]
    bad = [a for a in algos if a not in algo_names() or a in ("sac", "controller")]
    if bad or not algos:
        raise ValueError(f"--algos: unknown or not a skill objective: {', '.join(bad) or '(none)'}; "
                         f"choose from {', '.join(a for a in algo_names() if a not in ('sac', 'controller'))}")
    return algos


def configs(a, algos) -> dict:
    """algo -> the Config it is timed with: `steps_per_sec.bench_config`'s sizes for each, the
    algorithm's own defaults, discrete skills, no observation normalisation."""
    from benchmarks.steps_per_sec import bench_config
    from jaxskills.train.config import validate

    out = {}
    for algo in algos:
        cfg = bench_config(a.env, a.backend, algo, a.num_envs, a.num_skills, a.batch_size, a.utd, hidden_of(a),
                           a.episode_length, a.iters_per_chunk)
        cfg = dataclasses.replace(cfg, skills="discrete", skill_dim=0, obs_norm_episodes=0)
        validate(cfg)  # a size the config refuses: one line per problem, before anything compiles
        out[algo] = cfg
    return out


def table(rows: dict, ratios: dict, base: str) -> str:
    """The rows as a markdown table, with each one's ratio of env steps/s to `base`'s."""
    lines = [f"| objective | env steps/s | updates/s | compile s | / {base} |", "| --- | --- | --- | --- | --- |"]
    for algo, r in rows.items():
        lines.append(f"| {algo} | {r['env_steps_per_sec']:,.0f} | {r['updates_per_sec']:,.0f} | "
                     f"{r['compile_s']:.1f} | {ratios[algo]:.2f} |")
    return "\n".join(lines)


def prepare(cfg):
    """(trainer, compiled interval, state after one warm-up interval, compile seconds)."""
    import time

    import jax

    from jaxskills.train.trainer import Trainer

    tr = Trainer(cfg)
    ts, _ = tr.fill(tr.init())
    t0 = time.time()
    chunk = tr.chunk.lower(ts).compile()
    compile_s = time.time() - t0
    ts, m = chunk(ts)
    jax.block_until_ready(m)
    return tr, chunk, ts, compile_s


def measure_all(cfgs: dict, rounds: int) -> dict:
    """algo -> its row: env steps/s and updates/s (medians over `rounds` rounds, each timing one
    interval of every objective in turn), compile seconds, the per-round rates."""
    import statistics
    import time

    import jax

    ready = {}
    for algo, cfg in cfgs.items():
        ready[algo] = list(prepare(cfg))
        print(f"{algo:8s} compiled in {ready[algo][3]:.1f}s", file=sys.stderr, flush=True)
    per = {a: [] for a in cfgs}
    for _ in range(rounds):
        for algo, r in ready.items():
            tr, chunk, ts, _ = r
            t0 = time.time()
            ts, m = chunk(ts)
            jax.block_until_ready(ts)
            dt = time.time() - t0
            r[2] = ts
            per[algo].append((tr.steps_per_chunk / dt, float(m["updates"]) / dt, bool(m["finite"])))
    dev = jax.devices()[0]
    rows = {}
    for algo, cfg in cfgs.items():
        tr = ready[algo][0]
        rows[algo] = {"algo": algo, "env": cfg.env, "backend": cfg.backend, "num_envs": cfg.num_envs,
                      "batch_size": cfg.batch_size, "utd": cfg.utd, "num_skills": cfg.num_skills,
                      "hidden": list(cfg.hidden), "iters_per_chunk": tr.iters_per_chunk,
                      "compile_s": ready[algo][3],
                      "env_steps_per_sec": statistics.median(x[0] for x in per[algo]),
                      "updates_per_sec": statistics.median(x[1] for x in per[algo]),
                      "rounds_env_steps_per_sec": [x[0] for x in per[algo]],
                      "finite": all(x[2] for x in per[algo]), "device": str(dev), "card": dev.device_kind}
    return rows


def main(argv=None):
    import statistics

    from jaxskills.train.errors import ConfigError

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(p, backend="spring", num_envs=32, num_skills=10, utd=0.125, algo=False)
    p.add_argument("--algos", default=",".join(ALGOS),
                   help="comma-separated; the ratios are to the first (default: %(default)s)")
    p.add_argument("--iters-per-chunk", type=int, default=50, help="iterations per compiled call")
    p.add_argument("--chunks", type=int, default=3,
                   help="timing rounds, one compiled interval of each objective per round (after one warm-up)")
    p.add_argument("--json", default=None, help="also write the result here")
    a = p.parse_args(argv)
    try:
        if a.iters_per_chunk < 1 or a.chunks < 1:
            raise ValueError(f"--iters-per-chunk and --chunks must be >= 1, got {a.iters_per_chunk}, {a.chunks}")
        cfgs = configs(a, parse_algos(a.algos))
    except (ValueError, ConfigError) as e:
        p.error(str(e).replace("\n", "; "))
    rows = measure_all(cfgs, a.chunks)
    base = next(iter(rows))
    ratios = {k: statistics.median(x / b for x, b in zip(r["rounds_env_steps_per_sec"],
                                                         rows[base]["rounds_env_steps_per_sec"]))
              for k, r in rows.items()}
    print(table(rows, ratios, base))
    first = rows[base]
    return emit({"env": a.env, "backend": first["backend"], "device": first["device"], "card": first["card"],
                 "num_envs": a.num_envs, "batch_size": a.batch_size, "utd": a.utd, "num_skills": a.num_skills,
                 "hidden": list(hidden_of(a)), "iters_per_chunk": a.iters_per_chunk, "rounds": a.chunks,
                 "baseline": base, "ratio_to_baseline": ratios, "objectives": rows}, a.json)


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
