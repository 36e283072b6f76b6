"""Scaling sweeps of the fused training step: throughput vs num_envs, num_skills, batch, UTD, seeds.

    python -m benchmarks.sweep --axis num_envs --values 1,4,16,64,256,1024,4096,8192 --out sweep_envs
    python -m benchmarks.sweep --axis num_skills --values 5,10,25,50,100 --num-envs 256 --out sweep_skills
    python -m benchmarks.sweep --axis num_envs --merge small.json,big.json --out sweep_envs   # join sweeps

Everything not swept is the peer config (halfcheetah, `spring`, batch 256, UTD 0.25, 256×256).
Each point is `benchmarks.steps_per_sec.measure` (its own compile, reported apart). Writes
OUT.json (one row per point) and OUT.png (env steps/s and updates/s against the swept value,
log-log). A point that fails (e.g. out of memory) is recorded with its error and the sweep goes on.
"""
from __future__ import annotations

from benchmarks.common import add_config_args, hidden_of

import argparse
import json

AXES = ("num_envs", "num_skills", "batch_size", "utd", "num_seeds")


def point(a, value):
    from benchmarks.steps_per_sec import bench_config, measure, with_fields

    kw = dict(num_envs=a.num_envs, num_skills=a.num_skills, batch_size=a.batch_size, utd=a.utd)
    seeds = 1
    if a.axis == "num_seeds":
        seeds = int(value)
    else:
        kw[a.axis] = type(kw[a.axis])(value)
    n = kw["num_envs"]
    upd = kw["utd"] * n
    if upd < 1:  # keep the updates per iteration whole: 1/k with k whole
        kw["utd"] = 1.0 / max(1, round(1 / upd)) / n
    else:
        kw["utd"] = round(upd) / n
    h = hidden_of(a)
    iters = max(1, a.steps_per_chunk // n)
    cfg = bench_config(a.env, a.backend, "diayn", n, kw["num_skills"], kw["batch_size"], kw["utd"], h,
                       a.episode_length, iters, buffer_size=max(100_000, 2 * kw["batch_size"], n),
                       min_replay=max(kw["batch_size"], n))
    if a.fast:  # as a `--preset fast` GPU run trains: the updates beside the env step, interleaved where it can run
        cfg = with_fields(cfg, {"schedule": "auto"})
    r = measure(cfg, chunks=a.chunks, num_seeds=seeds)
    r["swept"] = {a.axis: value}
    return r


def _write_json(rows, out):
    with open(out + ".json", "w") as f:
        json.dump(rows, f, indent=1)


def plot(rows, axis, path):
    from jaxskills.analysis.plots import plt

    ok = [r for r in rows if "error" not in r]
    x = [r["swept"][axis] for r in ok]
    key = "seeds_env_steps_per_sec" if axis == "num_seeds" else "env_steps_per_sec"
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.loglog(x, [r[key] for r in ok], "o-", label="env steps/s")
    ax.loglog(x, [r["updates_per_sec"] for r in ok], "s--", label="updates/s (one seed)")
    ax.set_xlabel(axis)
    ax.set_title(f"{ok[0]['env']} {ok[0]['backend']} on {ok[0].get('card', ok[0]['device'])}" if ok else axis, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--axis", choices=AXES, required=True)
    p.add_argument("--values", default=None, help="comma-separated values of --axis")
    p.add_argument("--merge", default=None,
                   help="comma-separated JSON files of earlier sweeps along --axis: join their rows (sorted by the "
                        "swept value) into OUT.json and OUT.png, measuring nothing")
    add_config_args(p, num_skills=50, algo=False)
    p.add_argument("--steps-per-chunk", type=int, default=25_600, help="env steps per timed compiled call")
    p.add_argument("--chunks", type=int, default=2)
    p.add_argument("--out", default="sweep")
    p.add_argument("--fast", action="store_true",
                   help="each point as a `--preset fast` GPU run trains it: schedule auto (the updates beside the env "
                        "step, the physics substeps among them where they can run; each row records its config)")
    a = p.parse_args(argv)
    if (a.values is None) == (a.merge is None):
        p.error("give one of --values (to measure) and --merge (to join earlier sweeps)")
    if a.merge:  # join earlier sweeps, measuring nothing
        rows = [r for f in a.merge.split(",") for r in json.load(open(f))]
        if any(a.axis not in r.get("swept", {}) for r in rows):
            p.error(f"--merge: every row must be a sweep along --axis {a.axis}")
        rows.sort(key=lambda r: r["swept"][a.axis])
    else:
        rows = []
        for v in a.values.split(","):
            v = float(v) if a.axis == "utd" else int(v)
            try:
                r = point(a, v)
            except Exception as e:  # noqa: BLE001 - record and go on (OOM at the big end)
                r = {"swept": {a.axis: v}, "error": f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"}
            rows.append(r)
            msg = r.get("error") or (f"{r.get('seeds_env_steps_per_sec', r['env_steps_per_sec']):,.0f} env steps/s, "
                                     f"{r['updates_per_sec']:,.0f} updates/s, compile {r['compile_s']:.1f}s")
            print(f"{a.axis}={v}: {msg}", flush=True)
            _write_json(rows, a.out)  # after each point: a sweep cut by a time limit keeps what it measured
    _write_json(rows, a.out)
    plot(rows, a.axis, a.out + ".png")
    print(f"wrote {a.out}.json and {a.out}.png ({len(rows)} points)")
    return rows


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
