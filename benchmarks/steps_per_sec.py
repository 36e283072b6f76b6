"""Env steps/s and gradient updates/s of the fused training step (compile time separate).

    python -m benchmarks.steps_per_sec --env halfcheetah --num-envs 256 --batch-size 256 --utd 0.25
    python -m benchmarks.steps_per_sec ... --variants sep,sep_flat_overlap   # A/B in one process

Prints a line per mode and one JSON object (also written to --json PATH).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time

import jax

from benchmarks.common import add_config_args, add_update_args, emit, hidden_of, trainer, update_knobs


def measure(cfg, chunks: int = 3, num_seeds: int = 1, sac_pass: str = "auto", unroll: int | None = None,
            flat_params: bool | None = None, schedule: str | None = None):
    """Time `chunks` training intervals past the buffer's fill-up (the program a run trains with)."""
    tr = trainer(cfg, sac_pass, flat_params, unroll, schedule)
    cfg = tr.cfg
    ts, _ = tr.fill(tr.init())
    t0 = time.time()
    chunk = tr.chunk.lower(ts).compile()
    compile_s = time.time() - t0
    ts, m = chunk(ts)  # warm-up
    jax.block_until_ready(m)
    t0 = time.time()
    ups = 0.0
    for _ in range(chunks):
        ts, m = chunk(ts)
        ups += float(m["updates"])
    jax.block_until_ready(ts)
    dt = time.time() - t0
    steps = chunks * tr.steps_per_chunk
    out = {"env": cfg.env, "backend": cfg.backend, "num_envs": cfg.num_envs, "batch_size": cfg.batch_size,
           "utd": cfg.utd, "num_skills": cfg.num_skills, "hidden": list(cfg.hidden),
           "iters_per_chunk": tr.iters_per_chunk, "compile_s": compile_s,
           "env_steps_per_sec": steps / dt, "updates_per_sec": ups / dt,
           "device": str(jax.devices()[0]), "card": jax.devices()[0].device_kind, "finite": bool(m["finite"]),
           "sac_one_pass": tr.sac.one_pass, "update_unroll": tr.update_unroll, "flat_params": tr.sac.flat,
           "schedule": tr.schedule, "xla_flags": os.environ.get("XLA_FLAGS", "")}
    if num_seeds > 1:
        tss, _ = tr.fill_seeds(tr.init_seeds(list(range(num_seeds))))
        t0 = time.time()
        tss, m = tr.chunk_seeds(tss)
        jax.block_until_ready(m)
        out["seeds_compile_s"] = time.time() - t0
        t0 = time.time()
        for _ in range(chunks):
            tss, m = tr.chunk_seeds(tss)
        jax.block_until_ready(tss)
        dt = time.time() - t0
        out["num_seeds"] = num_seeds
        out["seeds_env_steps_per_sec"] = num_seeds * steps / dt
        out["seeds_vs_sequential"] = out["seeds_env_steps_per_sec"] / out["env_steps_per_sec"]
    return out


VARIANTS = {  # the update's layouts, A/B in one process (--variants)
    "one": dict(sac_pass="one", flat_params=False),  # SAC's losses in one pass, per-leaf parameters
    "one_flat": dict(sac_pass="one", flat_params=True),  # ... one parameter vector per network
    "sep": dict(sac_pass="separate", flat_params=False),  # SAC's losses one by one (every backend's default)
    "sep_flat": dict(sac_pass="separate", flat_params=True),  # ... flat (the GPU's default)
    # the updates sample the buffer before this step's insert, independent of the env step
    "sep_overlap": dict(sac_pass="separate", flat_params=False, schedule="overlap"),
    "sep_flat_overlap": dict(sac_pass="separate", flat_params=True, schedule="overlap"),
    # ... and the env's physics substeps inside the update loop (the `fast` preset on one GPU)
    "sep_flat_inter": dict(sac_pass="separate", flat_params=True, schedule="interleave"),
}


def bench_config(env, backend=None, algo="diayn", num_envs=64, num_skills=50, batch_size=256, utd=0.25,
                 hidden=(256, 256), episode_length=1000, iters_per_chunk=100, buffer_size=100_000,
                 min_replay=None):
    """The `paper` preset with a benchmark's sizes: one logging interval = `iters_per_chunk`
    iterations (one compiled call), discriminator as wide as the policy, 10M steps (never reached)."""
    from jaxskills.train.config import make_config

    kw = dict(algo=algo, num_envs=num_envs, num_skills=num_skills, batch_size=batch_size, utd=utd,
              hidden=tuple(hidden), disc_hidden=tuple(hidden), episode_length=episode_length,
              log_every=iters_per_chunk * num_envs, buffer_size=max(buffer_size, batch_size, num_envs),
              min_replay=min_replay or batch_size, total_steps=10_000_000)
    if backend:
        kw["backend"] = backend
    return make_config("paper", env, **kw)


def main(argv=None):

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(p, backend=None, num_envs=64, num_skills=50)
    p.add_argument("--iters-per-chunk", type=int, default=100, help="iterations per compiled call")
    p.add_argument("--chunks", type=int, default=3, help="timed compiled calls")
    p.add_argument("--num-seeds", type=int, default=1, help="also time S seeds vmapped in one step")
    add_update_args(p)
    p.add_argument("--variants", default=None,
                   help="A/B in one process, comma-separated: " + ", ".join(VARIANTS) + " (one: SAC's losses in "
                        "one pass, sep: one by one; flat: one parameter vector per network; overlap, inter: "
                        "--schedule); replaces --sac-pass/--flat-params/--schedule")
    p.add_argument("--disc-passes", type=float, default=0.0,
                   help="Config.disc_passes (what trains on option ends, VIC's q and p^C, VALOR's decoder, the "
                        "proposal's prior, steps once per batch_size / P new ends; 0: every update)")
    p.add_argument("--json", default=None, help="also write the result here")
    a = p.parse_args(argv)
    h = hidden_of(a)
    cfg = bench_config(a.env, a.backend, a.algo, a.num_envs, a.num_skills, a.batch_size, a.utd, h,
                       a.episode_length, a.iters_per_chunk)
    if a.disc_passes:
        cfg = dataclasses.replace(cfg, disc_passes=a.disc_passes)
    if a.variants:
        rows = {}
        for v in a.variants.split(","):
            if v not in VARIANTS:
                p.error(f"--variants: unknown {v!r} (choose from {', '.join(VARIANTS)})")
            try:
                r = measure(cfg, a.chunks, unroll=a.unroll, **{"sac_pass": a.sac_pass, **VARIANTS[v]})
            except Exception as e:  # one variant failing to compile or run (e.g. on a GPU) keeps the others
                print(f"{v:10s} failed: {type(e).__name__}: {str(e).splitlines()[0][:300]}")
                rows[v] = {"error": f"{type(e).__name__}: {e}"[:2000]}
                continue
            print(f"{v:10s} {r['env_steps_per_sec']:,.0f} env steps/s, {r['updates_per_sec']:,.0f} updates/s "
                  f"(compile {r['compile_s']:.1f}s) on {r['device']}")
            rows[v if v not in rows else f"{v}#{sum(k.split('#')[0] == v for k in rows) + 1}"] = r  # a repeat keeps both
        return emit({"variants": rows}, a.json)
    try:
        r = measure(cfg, a.chunks, num_seeds=a.num_seeds, **update_knobs(a))
    except ValueError as e:  # a config the knobs can't take: one line, before compiling
        p.error(str(e))
    print(f"fused:   {r['env_steps_per_sec']:,.0f} env steps/s, {r['updates_per_sec']:,.0f} updates/s "
          f"(compile {r['compile_s']:.1f}s) on {r['device']}")
    if a.num_seeds > 1:
        print(f"{a.num_seeds} seeds vmapped: {r['seeds_env_steps_per_sec']:,.0f} env steps/s in all, "
              f"{r['seeds_vs_sequential']:.2f}x one seed at a time")
    return emit(r, a.json)


if __name__ == "__main__":
    main()
