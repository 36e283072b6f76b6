"""Pre-training speed on MuJoCo Playground's DMC walker beside DIAYN on Brax HalfCheetah, same sizes,
side by side in one process, plus each env's raw stepping rate.

    python -m benchmarks.playground_speed                      # GPU-sized defaults (256 envs)
    python -m benchmarks.playground_speed --num-envs 4 --iters-per-chunk 10 --chunks 2   # CPU, tiny

For each env: DIAYN's fused training step (`steps_per_sec.measure`: compile time apart, buffer
past min_replay before timing) and a jitted scan of the vmapped env step alone with random
actions (physics + auto-reset, no learning). Prints one JSON line (also written to --json PATH).
Walker's MJX physics steps 10 substeps of 2.5 ms per 25 ms control step (dm_control's); brax's
halfcheetah (backend --brax-backend) 5 per 50 ms: the env steps are not the same amount of physics.
"""
from __future__ import annotations

import argparse

import jax

from benchmarks.common import emit
from benchmarks.env_backends import bench
from benchmarks.steps_per_sec import bench_config, measure


def raw_env_steps_per_sec(env, backend, num_envs, episode_length, steps):
    r = bench(env, backend, num_envs, steps, episode_length)
    return {"raw_env_steps_per_sec": r["env_steps_per_sec"], "raw_compile_s": r["compile_s"]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--walker", default="dmc_walker_walk", help="the Playground env")
    p.add_argument("--brax-env", default="halfcheetah")
    p.add_argument("--brax-backend", default="spring", help="brax pipeline of the reference (spring: the peers' one)")
    p.add_argument("--num-envs", type=int, default=256)
    p.add_argument("--num-skills", type=int, default=16, help="URLB's skill_dim")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--utd", type=float, default=0.25)
    p.add_argument("--hidden", default="256,256")
    p.add_argument("--episode-length", type=int, default=1000)
    p.add_argument("--iters-per-chunk", type=int, default=100, help="iterations per compiled call")
    p.add_argument("--chunks", type=int, default=3, help="timed calls")
    p.add_argument("--raw-steps", type=int, default=100, help="iterations of the raw env scan (0: skip it)")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    hidden = tuple(int(x) for x in a.hidden.split(","))
    out = {"num_envs": a.num_envs, "num_skills": a.num_skills, "batch_size": a.batch_size, "utd": a.utd,
           "hidden": list(hidden), "episode_length": a.episode_length, "device": str(jax.devices()[0]),
           "card": jax.devices()[0].device_kind}
    for key, env, backend in (("walker", a.walker, None), ("brax", a.brax_env, a.brax_backend)):
        cfg = bench_config(env, backend, "diayn", a.num_envs, a.num_skills, a.batch_size, a.utd, hidden,
                           a.episode_length, a.iters_per_chunk)
        m = measure(cfg, chunks=a.chunks)
        r = {"env": env, "backend": m["backend"], "env_steps_per_sec": m["env_steps_per_sec"],
             "updates_per_sec": m["updates_per_sec"], "compile_s": m["compile_s"], "finite": m["finite"]}
        if a.raw_steps:
            r.update(raw_env_steps_per_sec(env, backend, a.num_envs, a.episode_length, a.raw_steps))
        out[key] = r
    out["walker_vs_brax"] = out["walker"]["env_steps_per_sec"] / out["brax"]["env_steps_per_sec"]
    if a.raw_steps:
        out["walker_vs_brax_raw"] = out["walker"]["raw_env_steps_per_sec"] / out["brax"]["raw_env_steps_per_sec"]
    return emit(out, a.json)


if __name__ == "__main__":
    main()
