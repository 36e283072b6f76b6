"""The seed paper's claims as measurements on evaluation data, with their thresholds and verdicts.

Bozic, Tadic, Nikolic, "Intrinsically motivated option learning: a comparative study" (§IV-V and
the supplementary text) make claims about what DIAYN's options do on each env. Each function here
takes per-option arrays (what `eval.json` or `jaxskills.report`'s `summary.json` hold for one seed)
and returns numbers; `CLAIMS` turns them into table rows. Nothing here trains or loads a run, so a
user can apply the metrics to their own runs:

    from jaxskills.analysis import claims
    rec = claims.seed_record(summary_json, eval_json, metrics_rows)   # one seed of one run
    claims.frac_full_episode(rec["length"], rec["episode_length"])

Verdicts (`verdict`): each seed is judged on its own against the threshold, and the seeds vote
(`seed_vote`, `SEED_MAJORITY`). A claim that a behaviour appears (options solve the task) is
*reproduced* as soon as a clear majority of seeds shows it, at any budget; one that a behaviour
never appears (options stay static) is *reproduced* only at the paper's own env-step total, and
*holds at N of M env steps* where a majority shows it earlier, since a longer run may still leave
it; a claim that fails is *not reproduced* only at the paper's total; seeds that split, or a
failure before the total, leave it *inconclusive*.
"""
from __future__ import annotations

import math

import numpy as np

REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE = "reproduced", "not reproduced", "inconclusive at this budget"
NO_DATA = "not run"
SEEDS_SPLIT = "inconclusive: the seeds disagree"
SPLIT = "split"  # seed_vote's answer where neither side has SEED_MAJORITY
# A claim holds (or fails) when it holds (fails) in at least this share of the seeds that measured
# it, each seed judged against the threshold on its own: 2 of 3, 2 of 2, 4 of 5, 3 of 4. Not the
# mean over seeds: one seed far past the threshold pulls the mean over it while most seeds miss
# (MountainCar in the `cpu` table: 60 %, 48 %, 46 % of options reach the goal, mean 51 %). Two
# thirds is the smallest clear majority of the three seeds the study trains, and unlike an
# interval over seeds it assumes nothing about a distribution that three samples cannot check.
SEED_MAJORITY = 2 / 3

# "most [of 50 options] solve" (§IV): more than half of them.
MOST = 0.5
# An option "moves" when its mean forward velocity exceeds this (m/s). A Hopper standing still
# drifts by a few cm/s; a hop forward or backward covers tens of cm per second.
MOVE_SPEED = 0.2
# "Meaningful" HalfCheetah / Ant behaviour (§IV: "one that resembles the optimal policy"):
# a forward speed of at least 1 m/s, a tenth of a running SAC cheetah's (~10 m/s, return ~10k
# over 1000 steps), far above the 0.04 m/s of a cheetah holding a pose.
MEANINGFUL_SPEED = 1.0
# "hold static states throughout entire episodes" (§IV, supplementary): more than half of the
# options are static (`classify.is_static` over the last half of the episode, the report's test).
STATIC_MAJORITY = 0.5
# "the discriminator's loss says the objective is solved" (Fig. 1, bottom right): the
# discriminator names the option of a deterministic rollout at least this often (chance: 1/K).
SOLVED_ACC = 0.9
# The supplementary counts of 20 sampled HalfCheetah options, and how far a measured share may be
# from the paper's (4 of 20 options either way) to count as the same.
PAPER_COUNTS_OF_20 = {"reachable_untrained": 11, "unrecoverable": 9, "semi-recoverable": 6,
                      "recoverable": 5}
COUNT_TOLERANCE = 0.2
# Campos et al.: DIAYN's skills "do not leave the first room": at most this share of skills ends
# outside the start room (1 of EDL's 10 skills).
LEAVE_ROOM_MAX = 0.1
# The paper's env-step totals (Eysenbach et al.'s budgets, which §IV replicates).
PAPER_STEPS = {"inverted_pendulum": 1_000_000, "mountain_car": 1_000_000, "humanoid": 20_000_000}
PAPER_STEPS_DEFAULT = 10_000_000
# EDL's mazes have no budget in the seed paper; Campos et al. train their skills for long: a
# claim about where they end is decided at 1M env steps (100k episodes of 10 skills).
MAZE_STEPS = 1_000_000


def paper_steps(env: str) -> int:
    if env.startswith(("maze_", "point_maze", "grid_")):
        return MAZE_STEPS
    return PAPER_STEPS.get(env, PAPER_STEPS_DEFAULT)


# --- metrics on one seed's per-option arrays ------------------------------------------------
def frac_full_episode(length, episode_length) -> float:
    """Share of options whose deterministic episode ran to the time limit (never terminated):
    InvertedPendulum balanced for the whole episode, Hopper stayed up."""
    return float(np.mean(np.asarray(length) >= episode_length))


def frac_reached_goal(length, episode_length) -> float:
    """MountainCar: share of options that reached the goal (the env's only termination)."""
    return float(np.mean(np.asarray(length) < episode_length))


def velocity_kinds(x_velocity, mask=None, speed: float = MOVE_SPEED) -> dict:
    """Counts of options moving forward (v > speed), backward (v < -speed) and still, among
    `mask` (default: all); plus the spread (max - min) of their velocities."""
    v = np.asarray(x_velocity, np.float64)
    v = v[np.asarray(mask, bool)] if mask is not None else v
    if v.size == 0:
        return {"forward": 0, "still": 0, "backward": 0, "spread": 0.0}
    return {"forward": int((v > speed).sum()), "still": int((np.abs(v) <= speed).sum()),
            "backward": int((v < -speed).sum()), "spread": float(v.max() - v.min())}


def frac_true(flags) -> float | None:
    if flags is None:
        return None
    return float(np.mean(np.asarray(flags, bool)))


def best_forward_velocity(x_velocity) -> float:
    return float(np.max(np.asarray(x_velocity, np.float64)))


def recoverability_shares(recoverability, reachable=None) -> dict:
    """Shares of options per recoverability class (and reachable with no training)."""
    rc = np.asarray(recoverability).astype(str)
    out = {c: float(np.mean(rc == c)) for c in ("unrecoverable", "semi-recoverable", "recoverable")}
    if reachable is not None:
        out["reachable_untrained"] = float(np.mean(np.asarray(reachable, bool)))
    return out


def mean_where(values, mask) -> float | None:
    """Mean of `values` over `mask`; None where the mask is empty."""
    v, m = np.asarray(values, np.float64), np.asarray(mask, bool)
    return float(v[m].mean()) if m.any() else None


# --- one seed's record from a run's files ---------------------------------------------------
def seed_record(summary: dict | None, eval_seed: dict, rows: list, seed_index: int = 0,
                episode_length: int = 1000, env_steps: int = 0, tail: int = 3) -> dict:
    """Everything the claims read for one seed of a run.

    `summary`: `jaxskills.report`'s summary dict for this seed (None: only eval.json's numbers);
    `eval_seed`: that seed's part of eval.json; `rows`: metrics.jsonl rows (`<k>_seeds` lists
    for --num-seeds runs); the final training metrics are the mean of the last `tail` rows."""
    rec = {"episode_length": int(episode_length), "env_steps": int(env_steps),
           "length": list(eval_seed["length"]), "x_velocity": list(eval_seed["x_velocity"]),
           "return": list(eval_seed["return"]), "disc_acc": list(eval_seed["disc_acc"]),
           "frac_outside_start_room": eval_seed.get("frac_outside_start_room"),
           "coverage_cells": eval_seed.get("coverage_cells"),
           "coverage_x_cells": eval_seed.get("coverage_x_cells")}
    if summary is not None:
        ps = summary["per_skill"]
        rec["static"] = [bool(p["static"]) for p in ps]
        rec["reachable_untrained"] = [bool(p["reachable_untrained"]) for p in ps]
        if all("recoverability" in p for p in ps):
            rec["recoverability"] = [p["recoverability"] for p in ps]
        ch = summary.get("chained")
        if ch:  # options chained as in training (a learned prior and option switching)
            rec["chained_static"] = ch["static"] / ch["episodes"]
            rec["chained_x_velocity"] = list(ch["x_velocity"])
        cov = summary.get("coverage") or {}
        if cov.get("frac_outside_start_room") is not None:
            rec["frac_outside_start_room"] = cov["frac_outside_start_room"]
    final = {}
    for k in ("disc_loss", "disc_acc", "log_q_mean", "entropy", "reward_intrinsic", "fresh_acc",
              "fresh_log_q", "effective_options"):
        vals = []
        for r in rows[-tail:]:
            v = r.get(f"{k}_seeds", [r.get(k)])
            v = v[seed_index] if len(v) > seed_index else None
            if v is not None and np.isfinite(v):
                vals.append(float(v))
        if vals:
            final[k] = float(np.mean(vals))
    rec["final"] = final
    return rec


# --- claims ---------------------------------------------------------------------------------
def seed_vote(passes) -> bool | str | None:
    """True where at least `SEED_MAJORITY` of the seeds that measured the claim pass it, False where
    that share fails it, `SPLIT` in between; None where no seed measured it (None entries)."""
    v = [bool(p) for p in passes if p is not None]
    if not v:
        return None
    need = math.ceil(SEED_MAJORITY * len(v) - 1e-9)
    if sum(v) >= need:
        return True
    if len(v) - sum(v) >= need:
        return False
    return SPLIT


def _steps_text(n: int) -> str:
    return f"{n / 1e6:g}M" if n >= 1e6 else f"{n / 1e3:g}k"


def pending(missing) -> str:
    """The verdict of a claim about several cells while some of them are not run."""
    return f"inconclusive: {' and '.join(missing)} not run"


def verdict(passed, decided: bool, positive: bool, env_steps: int = 0, paper_total: int = 0) -> str:
    """`passed`: the seeds' vote (`seed_vote`: True / False / SPLIT; None: not measured). `decided`:
    the run had the paper's env-step total. A positive claim (a behaviour appears) is reproduced at
    any budget; a negative one only at the paper's, before which it "holds at N of M env steps"; a
    failure is decided only at the paper's budget."""
    if passed is None:
        return NO_DATA
    if passed == SPLIT:  # before the paper's total, more steps may still settle it
        return SEEDS_SPLIT if decided else INCONCLUSIVE
    if passed:
        if positive or decided:
            return REPRODUCED
        if env_steps and paper_total:
            return f"holds at {_steps_text(env_steps)} of {_steps_text(paper_total)} env steps"
        return INCONCLUSIVE
    return NOT_REPRODUCED if decided else INCONCLUSIVE


def _votes_text(passes) -> str:
    v = [p for p in passes if p is not None]
    return f"passes in {sum(map(bool, v))} of {len(v)} seed(s)" if v else ""


def _stats(values):
    v = [float(x) for x in values if x is not None and np.isfinite(x)]
    if not v:
        return None
    return {"mean": float(np.mean(v)), "min": float(np.min(v)), "max": float(np.max(v)),
            "per_seed": v}


def _fmt(s, pct=False):
    """mean [min, max] over seeds, then every seed's value."""
    if s is None:
        return "n/a"
    f = (lambda x: f"{100 * x:.0f}%") if pct else (lambda x: f"{x:.3g}")
    if s["min"] == s["max"]:
        return f(s["mean"]) + (f" (all {len(s['per_seed'])} seeds)" if len(s["per_seed"]) > 1 else "")
    return f"{f(s['mean'])} [{f(s['min'])}, {f(s['max'])}] (seeds {', '.join(map(f, s['per_seed']))})"


def _decided(recs, env):
    return bool(recs) and all(r["env_steps"] >= paper_steps(env) for r in recs)


def _row(num, section, claim, metric, threshold, measured, passes, positive, cells, by_env,
         values=None):
    """A table row. `passes`: per seed, whether that seed meets the threshold (None: not measured);
    `by_env`: {env: seed records} whose env-step totals decide whether the claim is decided."""
    vote = seed_vote(passes or [])
    decided = bool(by_env) and all(_decided(recs, env) for env, recs in by_env)
    steps = min((r["env_steps"] for _, recs in by_env for r in recs), default=0)
    paper = max((paper_steps(env) for env, _ in by_env), default=0)
    votes = _votes_text(passes or [])
    return {"claim": num, "section": section, "text": claim, "metric": metric,
            "threshold": threshold, "measured": measured + (f"; {votes}" if votes else ""),
            "values": values or {}, "seed_passes": [None if p is None else bool(p) for p in passes or []],
            "verdict": verdict(vote, decided, positive, steps, paper), "cells": cells}


def _solve_claim(num, section, text, env, recs, metric_name, fn):
    cell = f"{env}/diayn"
    thr = f"> {MOST:.0%} of options"
    if not recs:
        return _row(num, section, text, metric_name, thr, "n/a", None, True, [cell], [])
    shares = [fn(r) for r in recs]
    s = _stats(shares)
    k = sorted({len(r["length"]) for r in recs})  # the run's own number of options
    return _row(num, section, text, metric_name, thr, f"{_fmt(s, pct=True)} of {' / '.join(map(str, k))} options",
                [x > MOST for x in shares], True, [cell], [(env, recs)], {"share": s})


def claim_hopper(recs):
    text = ("Hopper: most options solve it, with diverse behaviours (\"confident strides forward\", "
            "\"tip-toeing in place\", \"hopping backwards\")")
    metric = (f"share of options that stay up the whole episode; forward / still / backward "
              f"options (|v| > {MOVE_SPEED} m/s moves) among them")
    thr = f"> {MOST:.0%} stay up, and at least one option of each kind"
    if not recs:
        return _row(3, "§IV", text, metric, thr, "n/a", None, True, ["hopper/diayn"], [])
    ups = [frac_full_episode(r["length"], r["episode_length"]) for r in recs]
    kinds = [velocity_kinds(r["x_velocity"], np.asarray(r["length"]) >= r["episode_length"])
             for r in recs]
    up = _stats(ups)
    ks = {k: _stats([d[k] for d in kinds]) for k in ("forward", "still", "backward", "spread")}
    passes = [u > MOST and all(d[k] >= 1 for k in ("forward", "still", "backward"))
              for u, d in zip(ups, kinds)]
    measured = (f"{_fmt(up, True)} up; forward {_fmt(ks['forward'])}, still {_fmt(ks['still'])}, "
                f"backward {_fmt(ks['backward'])}; v spread {_fmt(ks['spread'])} m/s")
    return _row(3, "§IV", text, metric, thr, measured, passes, True, ["hopper/diayn"],
                [("hopper", recs)], {"up": up, **ks})


def _static_failure(num, env, recs, text):
    metric = ("share of static options; best option's forward velocity; the discriminator's "
              "accuracy on deterministic rollouts; final discriminator loss")
    thr = (f"> {STATIC_MAJORITY:.0%} static, best < {MEANINGFUL_SPEED} m/s, accuracy >= "
           f"{SOLVED_ACC:.0%}")
    cell = f"{env}/diayn"
    if not recs:
        return _row(num, "§IV", text, metric, thr, "n/a", None, False, [cell], [])
    sts = [frac_true(r.get("static")) for r in recs]
    bests = [best_forward_velocity(r["x_velocity"]) for r in recs]
    accs = [float(np.nanmean(r["disc_acc"])) for r in recs]
    st, best, acc = _stats(sts), _stats(bests), _stats(accs)
    loss = _stats([r["final"].get("disc_loss") for r in recs])
    passes = [None if s_ is None else (s_ > STATIC_MAJORITY and b < MEANINGFUL_SPEED and a >= SOLVED_ACC)
              for s_, b, a in zip(sts, bests, accs)]
    measured = (f"static {_fmt(st, True)}; best v {_fmt(best)} m/s; accuracy {_fmt(acc, True)}; "
                f"disc loss {_fmt(loss)}")
    return _row(num, "§IV", text, metric, thr, measured, passes, False, [cell], [(env, recs)],
                {"static": st, "best_velocity": best, "eval_acc": acc, "disc_loss": loss})


def claim_budget_control(recs_fast, recs_ctrl):
    text = ("Control for the budget: is HalfCheetah static because the budget's preset makes fewer "
            "updates per env step than the paper? DIAYN with the same envs and batch at the paper's "
            "1 update per env step")
    metric = "share of static options and best forward velocity, control beside DIAYN"
    thr = "the control is static too (> 50 % static, best < 1 m/s): the paper's effect, not under-training"
    cells = ["halfcheetah/diayn", "halfcheetah/diayn-utd1"]
    if not recs_ctrl:
        return _row("4b", "§IV", text, metric, thr, "n/a", None, False, cells, [])
    sts = [frac_true(r.get("static")) for r in recs_ctrl]
    bests = [best_forward_velocity(r["x_velocity"]) for r in recs_ctrl]
    st, best = _stats(sts), _stats(bests)
    st_f = _stats([frac_true(r.get("static")) for r in recs_fast]) if recs_fast else None
    passes = [None if s_ is None else (s_ > STATIC_MAJORITY and b < MEANINGFUL_SPEED) for s_, b in zip(sts, bests)]
    measured = f"control static {_fmt(st, True)}, best v {_fmt(best)} m/s; DIAYN static {_fmt(st_f, True)}"
    return _row("4b", "§IV", text, metric, thr, measured, passes, False, cells, [("halfcheetah", recs_ctrl)],
                {"static": st, "best_velocity": best, "static_diayn": st_f})


def claim_counts(recs):
    text = ("Of 20 sampled HalfCheetah options, 11 are reachable with no training; 9 end in "
            "unrecoverable states, 6 semi-recoverable, 5 recoverable")
    metric = "the report's classification of all options, scaled to 20"
    thr = f"each share within {COUNT_TOLERANCE:.0%} (4 of 20) of the paper's"
    cell = ["halfcheetah/diayn"]
    recs = [r for r in recs if "recoverability" in r]
    if not recs:
        return _row(6, "suppl.", text, metric, thr, "n/a", None, False, cell, [])
    shares = [recoverability_shares(r["recoverability"], r["reachable_untrained"]) for r in recs]
    st = {k: _stats([s[k] for s in shares]) for k in PAPER_COUNTS_OF_20}
    passes = [all(abs(s[k] - n / 20) <= COUNT_TOLERANCE for k, n in PAPER_COUNTS_OF_20.items()) for s in shares]
    measured = "; ".join(f"{k} {20 * st[k]['mean']:.1f} (paper {n}; seeds "
                         f"{', '.join(f'{20 * x:.1f}' for x in st[k]['per_seed'])})"
                         for k, n in PAPER_COUNTS_OF_20.items())
    return _row(6, "suppl.", text, metric, thr, measured, passes, False, cell, [("halfcheetah", recs)],
                {k: v for k, v in st.items()})


def claim_maze(by_cell):
    text = ("Campos et al. (§III, §V): DIAYN's skills do not leave the maze's first room (beside VIC "
            "and VALOR)")
    metric = "share of skills whose final state is outside the start room"
    thr = f"DIAYN <= {LEAVE_ROOM_MAX:.0%}"
    env = "maze_square_bottleneck"
    cells = [f"{env}/{a}" for a in ("diayn", "vic", "valor")]
    outs = {a: [r.get("frac_outside_start_room") for r in by_cell.get(f"{env}/{a}", [])]
            for a in ("diayn", "vic", "valor")}
    st = {a: _stats(v) for a, v in outs.items()}
    cov = {a: _stats([r.get("coverage_cells") for r in by_cell.get(f"{env}/{a}", [])])
           for a in ("diayn", "vic", "valor")}
    if st["diayn"] is None:
        return _row(7, "§III, §V", text, metric, thr, "n/a", None, False, cells, [])
    measured = "; ".join(f"{a} {_fmt(st[a], True)} ({_fmt(cov[a])} cells)" for a in st)
    passes = [None if x is None else x <= LEAVE_ROOM_MAX for x in outs["diayn"]]
    return _row(7, "§III, §V", text, metric, thr, measured + " (the vote: DIAYN's seeds)", passes, False,
                cells, [(env, by_cell[f"{env}/diayn"])], {"outside": st, "cells_visited": cov})


def claim_proposal(by_cell):
    text = ("§V: with a learned prior and option switching, fewer options settle in static or "
            "unrecoverable states than with DIAYN, and the intrinsic reward is lower where they do")
    metric = ("share of static and of unrecoverable options; discriminator accuracy on the static "
              "options' rollouts (what DIAYN's reward log q - log p pays them)")
    thr = ("proposal and VIC below DIAYN on both shares (none either where DIAYN has none), and on "
           "the static options' accuracy")
    names = ("diayn", "proposal", "vic")
    cells = [f"halfcheetah/{a}" for a in names]
    # VALOR (fixed prior, no switching: the other design axis) is shown beside them, outside the verdict
    shown = names + (("valor",) if by_cell.get("halfcheetah/valor") else ())
    per_seed, vals = {}, {}
    for a in shown:
        recs = by_cell.get(f"halfcheetah/{a}", [])
        per_seed[a] = [{"static": frac_true(r.get("static")),
                        "unrecoverable": recoverability_shares(r["recoverability"])["unrecoverable"]
                        if "recoverability" in r else None,
                        "static_acc": mean_where(r["disc_acc"], r["static"]) if r.get("static") is not None
                        else None} for r in recs]
        vals[a] = {k: _stats([p[k] for p in per_seed[a]]) for k in ("static", "unrecoverable", "static_acc")}
    if vals["diayn"]["static"] is None or all(vals[a]["static"] is None for a in names[1:]):
        return _row(8, "§V", text, metric, thr, "n/a", None, False, cells, [], vals)

    def lower(x, y, k):
        if x is None or y is None:
            return x is None and k == "static_acc"  # no static option: nothing is paid there
        if k != "static_acc" and y == 0:  # DIAYN has none (a 10M HalfCheetah has no unrecoverable
            return x == 0  # option): "fewer" cannot hold, so the share is met by having none either
        return x < y

    present = [a for a in names[1:] if vals[a]["static"] is not None]
    # seed i of each algorithm against seed i of DIAYN (the same seed, a paired comparison)
    n = min(len(per_seed[a]) for a in ("diayn", *present))
    passes = [None if per_seed["diayn"][i]["static"] is None else
              all(lower(per_seed[a][i][k], per_seed["diayn"][i][k], k)
                  for a in present for k in ("static", "unrecoverable", "static_acc")) for i in range(n)]
    # options chained as they are used (each drawn from the prior where the last ended), beside
    # the verdict, which reads each option held for a whole episode, as DIAYN's are
    # (a seed analysed without chained rollouts has none: the row says how many seeds have them)
    recs = {a: by_cell.get(f"halfcheetah/{a}", []) for a in names[1:]}
    chained = {a: _stats([r.get("chained_static") for r in recs[a]]) for a in names[1:]}

    def chained_text(a):
        if not chained.get(a):
            return ""
        k, n = len(chained[a]["per_seed"]), len(recs[a])
        return (f", chained as trained: static {_fmt(chained[a], True)} of episodes"
                + (f" ({k} of {n} seeds)" if k < n else ""))

    measured = "; ".join(f"{a}: static {_fmt(vals[a]['static'], True)}, unrecoverable "
                         f"{_fmt(vals[a]['unrecoverable'], True)}, acc of static "
                         f"{_fmt(vals[a]['static_acc'], True)}" + chained_text(a) for a in names)
    if "valor" in vals:
        v = vals["valor"]
        measured += (f"; for reference, valor: static {_fmt(v['static'], True)}, unrecoverable "
                     f"{_fmt(v['unrecoverable'], True)}, acc of static {_fmt(v['static_acc'], True)}")
    row = _row(8, "§V", text, metric, thr, measured, passes, False, cells,
               [("halfcheetah", by_cell[c]) for c in cells if by_cell.get(c)], vals)
    missing = [a for a in names[1:] if a not in present]
    if missing and row["verdict"] != NOT_REPRODUCED:
        # the claim is about both designs: what the present one shows cannot decide it alone,
        # unless it already fails (then the missing one cannot rescue it)
        row["verdict"] = pending(missing)
    return row


def evaluate_claims(by_cell: dict) -> list:
    """All claim rows from {cell id ("env/algo"): [seed record, ...]}."""
    g = lambda c: by_cell.get(c, [])  # noqa: E731
    return [
        _solve_claim(1, "§IV", "InvertedPendulum: \"most\" options solve it", "inverted_pendulum",
                     g("inverted_pendulum/diayn"), "share of options whose deterministic episode "
                     "balances the pole for the whole episode",
                     lambda r: frac_full_episode(r["length"], r["episode_length"])),
        _solve_claim(2, "§IV", "MountainCar: most options solve it", "mountain_car",
                     g("mountain_car/diayn"), "share of options that reach the goal",
                     lambda r: frac_reached_goal(r["length"], r["episode_length"])),
        claim_hopper(g("hopper/diayn")),
        _static_failure(4, "halfcheetah", g("halfcheetah/diayn"),
                        "HalfCheetah: \"none learned any meaningful behaviors\"; options \"hold static "
                        "states throughout entire episodes\" while the discriminator's loss says the "
                        "objective is solved"),
        claim_budget_control(g("halfcheetah/diayn"), g("halfcheetah/diayn-utd1")),
        _static_failure(5, "ant", g("ant/diayn"), "Ant: the same failure as HalfCheetah"),
        claim_counts(g("halfcheetah/diayn")),
        claim_maze(by_cell),
        claim_proposal(by_cell),
    ]


# --- beyond the paper ------------------------------------------------------------------------
# Issue 43's question, asked of the methods that came after the paper: do metric-aware skills
# (METRA, LSD: paid for how far a skill moves) avoid DIAYN's static poses? Measured beside DIAYN
# with the same metrics, and kept out of the paper's verdicts: no threshold, no vote.
BEYOND_ALGOS = ("diayn", "metra", "lsd")
BEYOND_ENVS = {  # env -> (what is compared, METRA's coverage metric there)
    "halfcheetah": (("static", "best_abs_velocity", "coverage_x_cells"), "x cells"),
    "ant": (("static", "best_abs_velocity", "coverage_cells", "ends_early"), "x-y cells"),
    "maze_square_bottleneck": (("outside_start_room", "coverage_cells"), "x-y cells"),
}
# rows of an env's table beyond its algorithms: METRA on the seed paper's Ant with either of its own
# Ant's differences (x-y observed, no termination: envs.brax_env.BRAX_VARIANTS), or both, to tell
# apart why METRA's skills there end their episodes (docs/FINDINGS.md §7)
BEYOND_VARIANTS = {"ant": (("ant_xy", "metra, x-y observed"), ("ant_noterm", "metra, no termination"),
                           ("ant_xy_noterm", "metra, both"))}
BEYOND_LABELS = {"static": "static", "best_abs_velocity": "best |v| (m/s)",
                 "coverage_x_cells": "coverage (x cells)", "coverage_cells": "coverage (x-y cells)",
                 "outside_start_room": "outside the start room", "ends_early": "ended by termination"}


def _beyond_value(rec, key):
    if key == "static":
        return frac_true(rec.get("static"))
    if key == "best_abs_velocity":
        return float(np.max(np.abs(np.asarray(rec["x_velocity"], np.float64))))
    if key == "outside_start_room":
        return rec.get("frac_outside_start_room")
    if key == "ends_early":  # the options whose deterministic episode ended before its time limit
        return float(np.mean(np.asarray(rec["length"]) < rec["episode_length"]))
    v = rec.get(key)
    return None if v is None else float(v)


def beyond_paper(by_cell: dict) -> list:
    """One row per (env, algorithm) of `BEYOND_ENVS` x `BEYOND_ALGOS`, then per variant of the env
    (`BEYOND_VARIANTS`), that has data: the env's metrics (mean [min, max] over seeds, and per
    seed), no verdict."""
    rows = []
    for env, (keys, _) in BEYOND_ENVS.items():
        named = [(f"{env}/{a}", a) for a in BEYOND_ALGOS] + [(f"{v}/metra", label)
                                                             for v, label in BEYOND_VARIANTS.get(env, ())]
        for cell, algo in named:
            recs = by_cell.get(cell, [])
            if not recs:
                continue
            vals = {k: _stats([_beyond_value(r, k) for r in recs]) for k in keys}
            pct = lambda k: k in ("static", "outside_start_room", "ends_early")  # noqa: E731
            rows.append({"env": env, "algo": algo, "cell": cell, "seeds": len(recs),
                         "env_steps": min(r["env_steps"] for r in recs), "values": vals,
                         "measured": {k: _fmt(vals[k], pct(k)) for k in keys}})
    return rows
