"""Raw env stepping throughput per Brax backend (random actions, one compiled scan).

    python -m benchmarks.env_backends --env halfcheetah --num-envs 64 --backends spring,generalized
"""
from __future__ import annotations

import argparse
import json
import time

import jax


def bench(env_name, backend, num_envs, steps, episode_length=1000):
    """Env steps/s of `steps` vmapped random-action steps (physics and auto-reset, no learning)
    in one compiled scan, timed on its second call; compile time apart."""
    from jaxskills.envs import make_env

    venv = make_env(env_name, backend, episode_length, num_envs)

    def run(vs, key):
        def body(c, k):
            vs = c
            k1, k2 = jax.random.split(k)
            a = jax.random.uniform(k1, (num_envs, venv.action_size), minval=-1, maxval=1)
            vs, out = venv.step(vs, a, k2)
            return vs, out.reward.mean()
        return jax.lax.scan(body, vs, jax.random.split(key, steps))

    vs = venv.reset(jax.random.PRNGKey(0))
    f = jax.jit(run)
    t0 = time.time()
    f = f.lower(vs, jax.random.PRNGKey(1)).compile()
    c = time.time() - t0
    vs, r = f(vs, jax.random.PRNGKey(1))
    jax.block_until_ready(r)
    t0 = time.time()
    vs, r = f(vs, jax.random.PRNGKey(2))
    jax.block_until_ready(r)
    dt = time.time() - t0
    return {"env": env_name, "backend": backend, "num_envs": num_envs,
            "env_steps_per_sec": steps * num_envs / dt, "compile_s": c, "device": str(jax.devices()[0])}


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--env", default="halfcheetah")
    p.add_argument("--backends", default="spring,positional,generalized,mjx")
    p.add_argument("--num-envs", default="64")
    p.add_argument("--steps", type=int, default=200)
    a = p.parse_args(argv)
    rows = []
    for n in [int(x) for x in a.num_envs.split(",")]:
        for b in a.backends.split(","):
            r = bench(a.env, b, n, a.steps)
            rows.append(r)
            print(f"{a.env:12s} {b:12s} {n:6d} envs {r['env_steps_per_sec']:12,.0f} env steps/s  compile {r['compile_s']:.1f}s", flush=True)
    print(json.dumps(rows))
    return rows


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
