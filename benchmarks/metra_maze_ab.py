"""A/B of METRA's settings on `maze_square_bottleneck` at the CI learning test's budget
(tests/test_metra_learning.py: 16k env steps, 16 envs, 64x64 networks), beside DIAYN at the
same sizes and seeds: the share of skills whose final state is outside the start room (claim 7's
metric), the skills' φ-direction accuracy and the run's seconds.

    python -m benchmarks.metra_maze_ab --variants diayn,metra,metra+fixed_alpha --seeds 0,1,2,3

Each variant is `--algo` plus Config fields over the test's sizes (VARIANTS; `+` joins them, e.g.
metra+lam1). Prints one line per run, a table of the means, and one JSON object (--json PATH).
"""
from __future__ import annotations

import argparse
import sys
import time

from benchmarks.common import emit

STEPS = 16_000
# the learning test's sizes (tests/test_metra_learning.py SIZES, without the seed)
SIZES = dict(num_envs=16, total_steps=STEPS, batch_size=128, utd=0.25, buffer_size=20_000, min_replay=512,
             hidden=(64, 64), disc_hidden=(64, 64), log_every=STEPS // 4)

VARIANTS = {
    "diayn": dict(algo="diayn"),
    "metra": dict(algo="metra"),  # METRA's own defaults (ALGO_DEFAULTS)
    "lsd": dict(algo="lsd"),
    # SAC as DIAYN's: a fixed α = 0.1 instead of auto-α
    "fixed_alpha": dict(auto_alpha=False),
    "te1": dict(target_entropy_per_dim=-1.0),  # SAC's own −|A| instead of METRA's −|A|/2
    "obsnorm": dict(obs_norm_episodes=1000),  # fixed statistics of 50-step random rollouts
    "lam1": dict(dual_lam=1.0),
    "eps1e-2": dict(dual_slack=1e-2),
    "philr1e-3": dict(disc_lr=1e-3),
    "philr1e-4": dict(disc_lr=1e-4),  # METRA's code: 1e-4 for every network
    "utd1": dict(utd=1.0),  # 4x the gradient steps
    "cont2": dict(skills="continuous", skill_dim=2),  # 2-D continuous skills (METRA's Ant)
    "skills4": dict(num_skills=4),
    "phi256": dict(disc_hidden=(256, 256)),
}


def variant(name: str) -> dict:
    """The Config fields of a `+`-joined variant name; one line naming an unknown part."""
    from benchmarks.steps_per_sec import variant_fields

    return variant_fields(name, VARIANTS)


def run_one(name: str, seed: int, steps: int = STEPS, sizes: dict | None = None) -> dict:
    from jaxskills.train.config import make_config
    from jaxskills.train.loop import train

    sz = dict(SIZES if sizes is None else sizes, total_steps=steps, log_every=max(steps // 4, 16), seed=seed)
    fields = variant(name)
    cfg = make_config("demo", "maze_square_bottleneck", **{**sz, **fields})
    t0 = time.time()
    _, _, rows, ev = train(cfg, quiet=True, evaluate=True)
    acc = sum(ev["disc_acc"]) / len(ev["disc_acc"])
    last = rows[-1]
    return {"variant": name, "seed": seed, "steps": steps, "outside": float(ev["frac_outside_start_room"]),
            "disc_acc": float(acc), "alpha": float(last.get("alpha", float("nan"))),
            "seconds": round(time.time() - t0, 1)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variants", default="diayn,metra,metra+fixed_alpha")
    p.add_argument("--seeds", default="0")
    p.add_argument("--steps", type=int, default=STEPS)
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    names = [v for v in a.variants.split(",") if v]
    try:
        for n in names:
            variant(n)
        seeds = [int(s) for s in a.seeds.split(",") if s]
    except ValueError as e:
        p.error(str(e))
    rows = []
    for n in names:
        for s in seeds:
            r = run_one(n, s, a.steps)
            rows.append(r)
            print(f"{n:24s} seed {s}: outside {r['outside']:.2f}  acc {r['disc_acc']:.2f}  "
                  f"alpha {r['alpha']:.3g}  {r['seconds']:.0f}s", file=sys.stderr, flush=True)
    print("| variant | seeds | outside the start room (mean) | per seed | φ accuracy (mean) |")
    print("| --- | --- | --- | --- | --- |")
    for n in names:
        rs = [r for r in rows if r["variant"] == n]
        print(f"| {n} | {len(rs)} | {sum(r['outside'] for r in rs) / len(rs):.3f} | "
              f"{', '.join('%.1f' % r['outside'] for r in rs)} | {sum(r['disc_acc'] for r in rs) / len(rs):.2f} |")
    return emit({"steps": a.steps, "sizes": {k: list(v) if isinstance(v, tuple) else v for k, v in SIZES.items()},
                 "runs": rows}, a.json)


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
