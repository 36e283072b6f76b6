"""Env steps/s and gradient updates/s of the fused training step (compile time separate).

    python -m benchmarks.steps_per_sec --env halfcheetah --backend spring --num-envs 256 --utd 0.25
    python -m benchmarks.steps_per_sec ... --variants serial,overlap,interleave   # A/B in one process
    python -m benchmarks.steps_per_sec ... --num-seeds 8    # also S seeds vmapped in one step

Every setting is a field of `jaxskills.train.config.Config` (`--set FIELD=VALUE` for any other);
a variant is a named set of such fields. Prints a line per variant and one JSON object (also
written to --json PATH). The timed program is the one the training loop runs past min_replay.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax

from benchmarks.common import add_config_args, emit, hidden_of

# how the updates are scheduled against the env step (`Config` fields, see schedule_fields)
SCHEDULES = ("serial", "overlap", "interleave", "auto")

# named Config overrides (and `sac_pass`, the one setting outside the Config); "a+b" in --variants
# merges them
VARIANTS = {
    "default": {},
    "separate": dict(sac_pass="separate"),  # SAC's losses one by one (the trainer's)
    "one_pass": dict(sac_pass="one"),  # in one forward/backward pass (benchmarks/sac_one_pass.py)
    "flat": dict(flat_params=True),  # one parameter vector per network (the GPU default)
    "per_leaf": dict(flat_params=False),  # one array per layer (the CPU default)
    **{s: dict(schedule=s) for s in SCHEDULES},
}


def schedule_fields(name: str) -> dict:
    """The Config fields of a schedule (serial: env step, then the updates; overlap: the updates
    sample the buffer before this iteration's insert; interleave: also the physics substeps inside
    the update loop; auto: as the `fast` preset, interleave where it can run)."""
    if name not in SCHEDULES:
        raise ValueError(f"unknown schedule {name!r} (choose from {', '.join(SCHEDULES)})")
    return {"schedule": name}


def with_fields(cfg, fields: dict):
    """cfg with `fields` replaced (a `schedule` entry through schedule_fields)."""
    fields = dict(fields)
    if "schedule" in fields:
        fields.update(schedule_fields(fields.pop("schedule")))
    return dataclasses.replace(cfg, **fields)


def variant_fields(name: str, variants: dict | None = None) -> dict:
    """The fields of a `+`-joined variant name over a table of named fields (default VARIANTS)."""
    table = VARIANTS if variants is None else variants
    out = {}
    for part in name.split("+"):
        if part not in table:
            raise ValueError(f"--variants: unknown {part!r} (choose from {', '.join(table)}; join with +)")
        out.update(table[part])
    return out


def add_field_args(p):
    """The Config fields a benchmark usually sets (defaults: the config's own)."""
    from benchmarks.sac_one_pass import SAC_PASSES

    p.add_argument("--sac-pass", choices=SAC_PASSES, default="separate",
                   help="SAC's losses one by one (the trainer's) or in one forward/backward pass "
                        "(benchmarks/sac_one_pass.py; `measure`'s sac_pass)")
    p.add_argument("--flat-params", action=argparse.BooleanOptionalAction, default=None,
                   help="Config.flat_params: each network's parameters as one vector (default: on a GPU)")
    p.add_argument("--schedule", choices=SCHEDULES, default=None,
                   help="the updates against the env step (serial, overlap, interleave, auto as --preset fast)")
    p.add_argument("--disc-passes", type=float, default=None,
                   help="Config.disc_passes (what trains on option ends steps once per batch_size / P new ends)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="any other Config field (a JSON value, or a string), repeatable")


def field_overrides(a) -> dict:
    """add_field_args' flags as Config overrides (None: left as the config has it)."""
    out = {k: getattr(a, k) for k in ("flat_params", "schedule", "disc_passes")
           if getattr(a, k) is not None}
    for item in a.set:
        k, sep, v = item.partition("=")
        if not sep:
            raise ValueError(f"--set {item!r}: expected FIELD=VALUE")
        try:
            v = json.loads(v)
        except json.JSONDecodeError:
            pass
        out[k.replace("-", "_")] = tuple(v) if isinstance(v, list) else v
    return out


def measure(cfg, chunks: int = 3, num_seeds: int = 1, sac_pass: str = "separate"):
    """Build a Trainer for cfg (sac_pass "one": SAC's losses in one pass), fill its buffer to
    min_replay (its own compiled scan, as a run does), then time `chunks` compiled training
    intervals after one warm-up."""
    from benchmarks.sac_one_pass import use_one_pass
    from jaxskills.train.trainer import Trainer

    tr = Trainer(cfg)
    if sac_pass == "one":
        use_one_pass(tr)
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
    out = {"env": cfg.env, "backend": cfg.backend, "algo": cfg.algo, "num_envs": cfg.num_envs,
           "batch_size": cfg.batch_size, "utd": cfg.utd, "num_skills": cfg.num_skills, "hidden": list(cfg.hidden),
           "iters_per_chunk": tr.iters_per_chunk, "compile_s": compile_s,
           "env_steps_per_sec": steps / dt, "updates_per_sec": ups / dt,
           "device": str(jax.devices()[0]), "card": jax.devices()[0].device_kind, "finite": bool(m["finite"]),
           "sac_pass": sac_pass, "config": json.loads(json.dumps(dataclasses.asdict(cfg), default=str)),
           "xla_flags": os.environ.get("XLA_FLAGS", "")}
    if num_seeds > 1:
        tss, _ = tr.fill_seeds(tr.layout.init_seeds(list(range(num_seeds))))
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
    add_field_args(p)
    p.add_argument("--variants", default=None,
                   help=f"A/B in one process, comma-separated, each a named set of Config fields applied over the "
                        f"flags above ({', '.join(VARIANTS)}; join with +, e.g. overlap+flat)")
    p.add_argument("--json", default=None, help="also write the result here")
    a = p.parse_args(argv)
    cfg = bench_config(a.env, a.backend, a.algo, a.num_envs, a.num_skills, a.batch_size, a.utd, hidden_of(a),
                       a.episode_length, a.iters_per_chunk)
    try:
        cfg = with_fields(cfg, field_overrides(a))
        variants = [(v, variant_fields(v)) for v in a.variants.split(",")] if a.variants else None
    except (ValueError, TypeError) as e:  # a flag the config can't take: one line, before compiling
        p.error(str(e))
    if variants:
        rows = {}
        for v, fields in variants:
            fields = dict(fields)
            sac_pass = fields.pop("sac_pass", a.sac_pass)
            try:
                r = measure(with_fields(cfg, fields), a.chunks, sac_pass=sac_pass)
            except Exception as e:  # one variant failing to compile or run (e.g. on a GPU) keeps the others
                print(f"{v:12s} failed: {type(e).__name__}: {str(e).splitlines()[0][:300]}")
                rows[v] = {"error": f"{type(e).__name__}: {e}"[:2000]}
                continue
            print(f"{v:12s} {r['env_steps_per_sec']:,.0f} env steps/s, {r['updates_per_sec']:,.0f} updates/s "
                  f"(compile {r['compile_s']:.1f}s) on {r['device']}", flush=True)
            rows[v if v not in rows else f"{v}#{sum(k.split('#')[0] == v for k in rows) + 1}"] = r  # a repeat keeps both
        return emit({"variants": rows}, a.json)
    r = measure(cfg, a.chunks, num_seeds=a.num_seeds, sac_pass=a.sac_pass)
    print(f"fused:   {r['env_steps_per_sec']:,.0f} env steps/s, {r['updates_per_sec']:,.0f} updates/s "
          f"(compile {r['compile_s']:.1f}s) on {r['device']}")
    if a.num_seeds > 1:
        print(f"{a.num_seeds} seeds vmapped: {r['seeds_env_steps_per_sec']:,.0f} env steps/s in all, "
              f"{r['seeds_vs_sequential']:.2f}x one seed at a time")
    return emit(r, a.json)


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
