"""Env steps/s and gradient updates/s of the fused training step (compile time separate).

    python -m benchmarks.steps_per_sec --env halfcheetah --num-envs 256 --batch-size 256 --utd 0.25
    python -m benchmarks.steps_per_sec ... --unfused     # also a Python loop over a jitted iteration

Prints a line per mode and one JSON object (also written to --json PATH).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import time

import jax

from benchmarks.common import add_config_args, add_update_args, emit, hidden_of, set_knobs, update_knobs


def measure(cfg, chunks: int = 3, unfused: bool = False, unfused_iters: int | None = None,
            num_seeds: int = 1, sac_pass: str = "auto", unroll: int | None = None, flat_params: bool | None = None,
            join_disc: bool = True, static_ready: bool = False, overlap: bool | None = None,
            select_reset: bool = False, interleave: bool = False, bias_in_dot: bool = False,
            split_matmuls: bool = False):
    from jaxskills.train.trainer import Trainer

    if sac_pass != "auto":  # A/B of SAC's one-pass update vs the separate losses (the default)
        cfg = dataclasses.replace(cfg, sac_pass=sac_pass)
    if overlap is not None:  # --overlap: the updates beside the env step
        cfg = dataclasses.replace(cfg, overlap=overlap)
    if interleave:  # --interleave: the env's physics substeps inside the update loop (needs --overlap)
        cfg = dataclasses.replace(cfg, overlap=True, interleave=True)
    tr = Trainer(cfg)
    tr.venv.reset_always = select_reset  # the env resets by select, no cond (VecEnv.reset_always)
    set_knobs(tr, flat_params, join_disc, unroll, bias_in_dot, split_matmuls)
    if static_ready and tr.update_every != 1:
        raise ValueError(f"--static-ready needs >= 1 update per iteration (utd x num_envs >= 1), "
                         f"got one every {tr.update_every} iterations")
    ts = tr.init()
    t0 = time.time()
    chunk = tr.chunk.lower(ts).compile()
    compile_s = time.time() - t0
    # warm-up chunks: fill the buffer past min_replay, so every timed iteration updates
    warm = 0
    while True:
        ts, m = chunk(ts)
        warm += tr.steps_per_chunk
        if warm >= cfg.min_replay + tr.steps_per_chunk:
            break
    jax.block_until_ready(m)
    if static_ready:  # past min_replay now: the training loop's program without the readiness cond
        t0 = time.time()
        chunk = tr.train_chunk_fn(ready=True).lower(ts).compile()
        compile_s += time.time() - t0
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
           "device": str(jax.devices()[0]), "card": jax.devices()[0].device_kind, "finite": bool(m["finite"]), "sac_one_pass": tr.sac.one_pass,
           "update_unroll": tr.update_unroll, "flat_params": tr.sac.flat,
           "join_disc": join_disc, "static_ready": static_ready, "overlap": cfg.overlap, "select_reset": select_reset,
           "interleave": tr.interleave_env, "bias_in_dot": bias_in_dot,
           "split_matmuls": split_matmuls, "xla_flags": os.environ.get("XLA_FLAGS", "")}
    if num_seeds > 1:
        tss = tr.init_seeds(list(range(num_seeds)))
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
    if unfused:
        n = unfused_iters or tr.iters_per_chunk
        t0 = time.time()
        it = tr.iterate.lower(ts).compile()
        out["unfused_compile_s"] = time.time() - t0
        ts, _ = it(ts)
        jax.block_until_ready(ts)
        t0 = time.time()
        for _ in range(n):
            ts, _ = it(ts)
        jax.block_until_ready(ts)
        dt = time.time() - t0
        out["unfused_env_steps_per_sec"] = n * cfg.num_envs / dt
        out["fusion_ratio"] = out["env_steps_per_sec"] / out["unfused_env_steps_per_sec"]
        # the same loop reading one number back per iteration, as a loop that logs, checks for NaN
        # or decides on the host does: the host then waits for every iteration (no async queue)
        t0 = time.time()
        for _ in range(n):
            ts, mi = it(ts)
            float(jax.tree.leaves(mi)[0])
        dt = time.time() - t0
        out["unfused_sync_env_steps_per_sec"] = n * cfg.num_envs / dt
        out["fusion_ratio_sync"] = out["env_steps_per_sec"] / out["unfused_sync_env_steps_per_sec"]
    return out


VARIANTS = {  # the update's layouts, A/B in one process (--variants)
    "own": dict(sac_pass="one", join_disc=False, flat_params=False),  # SAC's one pass, the discriminator's own step, per-leaf
    "join": dict(sac_pass="one", join_disc=True, flat_params=False),  # + the discriminator in the critic ensemble
    "flat": dict(sac_pass="one", join_disc=False, flat_params=True),  # own step, one parameter vector per network
    "join_flat": dict(sac_pass="one", join_disc=True, flat_params=True),  # the GPU default until batch 14
    "sep": dict(sac_pass="separate", join_disc=False, flat_params=False),  # SAC's losses one by one (the CPU default)
    "sep_flat": dict(sac_pass="separate", join_disc=False, flat_params=True),  # the GPU default since batch 14
    "join_flat_static": dict(sac_pass="one", join_disc=True, flat_params=True, static_ready=True),  # no readiness cond
    "sep_flat_static": dict(sac_pass="separate", join_disc=False, flat_params=True, static_ready=True),
    # --overlap: the updates sample the buffer before this step's insert, independent of the env step
    "sep_overlap": dict(sac_pass="separate", join_disc=False, flat_params=False, overlap=True),
    "sep_flat_overlap": dict(sac_pass="separate", join_disc=False, flat_params=True, overlap=True),
    "sep_flat_overlap_static": dict(sac_pass="separate", join_disc=False, flat_params=True, overlap=True,
                                    static_ready=True),
    # ... and the env's resets by select, without the per-step reset cond (VecEnv.reset_always)
    "sep_flat_overlap_static_select": dict(sac_pass="separate", join_disc=False, flat_params=True, overlap=True,
                                           static_ready=True, select_reset=True),
    # ... and the env's physics substeps inside the update loop (Trainer.interleave_env)
    "sep_flat_overlap_static_inter": dict(sac_pass="separate", join_disc=False, flat_params=True, overlap=True,
                                          static_ready=True, interleave=True),
    # ... and each layer's bias inside its matmul (Trainer.set_bias_in_dot)
    "sep_flat_overlap_static_inter_bias": dict(sac_pass="separate", join_disc=False, flat_params=True, overlap=True,
                                               static_ready=True, interleave=True, bias_in_dot=True),
    "sep_flat_overlap_static_bias": dict(sac_pass="separate", join_disc=False, flat_params=True, overlap=True,
                                         static_ready=True, bias_in_dot=True),
    # ... and the critic's first layer and the policy's output layer as two matmuls each (Trainer.set_split_matmuls)
    "sep_flat_overlap_static_inter_split": dict(sac_pass="separate", join_disc=False, flat_params=True, overlap=True,
                                                static_ready=True, interleave=True, split_matmuls=True),
    "sep_flat_overlap_inter": dict(sac_pass="separate", join_disc=False, flat_params=True, overlap=True,
                                   interleave=True),
    "sep_flat_static_select": dict(sac_pass="separate", join_disc=False, flat_params=True, static_ready=True,
                                   select_reset=True),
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
    p.add_argument("--unfused", action="store_true", help="also time a Python loop over a jitted iteration")
    p.add_argument("--num-seeds", type=int, default=1, help="also time S seeds vmapped in one step")
    add_update_args(p)
    p.add_argument("--variants", default=None,
                   help="A/B in one process, comma-separated; SAC's one pass: own (the discriminator's own "
                        "step), join (in SAC's critic ensemble), flat (own step, one parameter vector per "
                        "network), join_flat; SAC's losses one by one with the discriminator's own step: sep, "
                        "sep_flat (the GPU default); join_flat_static, sep_flat_static: without the "
                        "per-iteration readiness cond; sep_overlap, sep_flat_overlap[_static]: --overlap; *_select: the "
                        "env's resets by select, without the reset cond; *_inter: the env's substeps inside the update loop; "
                        "*_bias: each layer's bias inside its matmul; *_split: the critic's first layer and the policy's output layer as "
                        "two matmuls each; replaces --sac-pass/--no-join-disc/--flat-params/--overlap/--bias-in-dot/"
                        "--split-matmuls")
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
        r = measure(cfg, a.chunks, a.unfused, num_seeds=a.num_seeds, **update_knobs(a))
    except ValueError as e:  # a config the knobs can't take: one line, before compiling
        p.error(str(e))
    print(f"fused:   {r['env_steps_per_sec']:,.0f} env steps/s, {r['updates_per_sec']:,.0f} updates/s "
          f"(compile {r['compile_s']:.1f}s) on {r['device']}")
    if a.unfused:
        print(f"unfused: {r['unfused_env_steps_per_sec']:,.0f} env steps/s; fusion ratio {r['fusion_ratio']:.2f}x")
        print(f"unfused, one number read back per iteration: {r['unfused_sync_env_steps_per_sec']:,.0f} env steps/s; "
              f"fusion ratio {r['fusion_ratio_sync']:.2f}x")
    if a.num_seeds > 1:
        print(f"{a.num_seeds} seeds vmapped: {r['seeds_env_steps_per_sec']:,.0f} env steps/s in all, "
              f"{r['seeds_vs_sequential']:.2f}x one seed at a time")
    return emit(r, a.json)


if __name__ == "__main__":
    main()
