"""A CI-sized learning check of METRA against DIAYN on `maze_square_bottleneck` (issue 43, claim
7's metric: the share of skills whose final state is outside the start room), at the same env
steps, sizes and seed. CPU, about a minute for the two runs."""
import numpy as np
import pytest

from jaxskills.train.config import make_config

STEPS = 16_000
SIZES = dict(num_envs=16, total_steps=STEPS, batch_size=128, utd=0.25, buffer_size=20_000, min_replay=512,
             hidden=(64, 64), disc_hidden=(64, 64), log_every=STEPS // 4, seed=0)


@pytest.fixture(scope="module")
def runs():
    from jaxskills.train.loop import train

    out = {}
    for algo in ("diayn", "metra"):
        cfg = make_config("demo", "maze_square_bottleneck", algo=algo, **SIZES)
        _, _, rows, ev = train(cfg, quiet=True, evaluate=True)
        out[algo] = rows, ev
    return out


def test_metra_learns_skills_that_move_apart_in_phi(runs):
    """METRA's own signal: its reward rises over the run, and each skill's φ-displacement over
    its evaluation rollout points closest to its own direction for most skills (chance: 1/10)."""
    rows, ev = runs["metra"]
    r = [row["metra_reward"] for row in rows if row["updates"]]
    assert r[-1] > 2 * r[0], r
    assert float(np.mean(ev["disc_acc"])) >= 0.3, ev["disc_acc"]
    assert all(np.isfinite(row["dual_lambda"]) and row["phi_dist_sq"] < 1.5 for row in rows if row["updates"])


@pytest.mark.xfail(strict=True, reason=(
    "measured on the CPU at these sizes (benchmarks/metra_maze_ab.py), the share of 10 skills "
    "outside the start room, seeds 0-3: DIAYN 0.2, 0.0, 0.1, 0.1 (mean 0.10); METRA with its "
    "defaults (auto-alpha to -|A|/2) 0.0, 0.1, 0.0, 0.1 (0.05), with alpha fixed at 0.1 0.0, 0.1, "
    "0.1, 0.0 (0.05), with fixed observation statistics (--obs-norm-episodes 1000) 0.1 on each "
    "seed (0.10), with phi's lr 1e-3 0.2, 0.1, 0.0, 0.1 (0.10). Seed 0 alone: phi lr 1e-4 0.1, "
    "initial lambda 1 0.1, target -|A| 0.0, 2-D continuous skills 0.0; at UTD 1 (4x the gradient "
    "steps) METRA 0.0, DIAYN 0.1. No setting beats DIAYN's 0.2 on seed 0, and none does on the "
    "mean over seeds 0-3; one skill is 0.1. METRA's skills spread to the start room's walls in "
    "different directions; the gap to the upper room is rarely explored at this budget, nor at "
    "the full 1M env steps with the demo preset (docs/study/cpu-full, 3 seeds: METRA 13%, DIAYN "
    "13%, LSD 20%); with the fast preset's 512 envs at 1M METRA leaves more often in every seed "
    "(docs/study/gpu: METRA 23%, LSD 27%, DIAYN 10%). strict: "
    "an XPASS fails, so a change that moves seed 0 past DIAYN is seen (then check more seeds first)"))
def test_metra_skills_end_outside_the_start_room_more_often_than_diayns(runs):
    out = {a: float(ev["frac_outside_start_room"]) for a, (_, ev) in runs.items()}
    assert out["metra"] > out["diayn"], out
