"""The seed paper's claims as measurements on evaluation data, with their thresholds and verdicts.

Bozic, Tadic, Nikolic, "Intrinsically motivated option learning: a comparative study" (§IV-V and
the supplementary text) make claims about what DIAYN's options do on each env. Each function here
takes per-option arrays (what `eval.json` or `jaxskills.report`'s `summary.json` hold for one seed)
and returns numbers; `CLAIMS` turns them into table rows. Nothing here trains or loads a run, so a
user can apply the metrics to their own runs:

    from jaxskills.analysis import claims
    rec = claims.seed_record(summary_json, eval_json, metrics_rows)   # one seed of one run
    claims.frac_full_episode(rec["length"], rec["episode_length"])

Verdicts (`verdict`): a claim that a behaviour appears (options solve the task) is *reproduced* as
soon as it is measured, at any budget; one that a behaviour never appears (options stay static)
is decided only at the paper's own env-step total, since a shorter run may simply not have got
there yet; anything not decided is *inconclusive at this budget*.
"""
from __future__ import annotations

import numpy as np

REPRODUCED, NOT_REPRODUCED, INCONCLUSIVE = "reproduced", "not reproduced", "inconclusive at this budget"
NO_DATA = "not run"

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
           "coverage_cells": eval_seed.get("coverage_cells")}
    if summary is not None:
        ps = summary["per_skill"]
        rec["static"] = [bool(p["static"]) for p in ps]
        rec["reachable_untrained"] = [bool(p["reachable_untrained"]) for p in ps]
        if all("recoverability" in p for p in ps):
            rec["recoverability"] = [p["recoverability"] for p in ps]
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
def verdict(passed: bool | None, decided: bool, positive: bool) -> str:
    """`passed`: the measurement agrees with the paper (None: not measured). `decided`: the run had
    the paper's env-step total. A positive claim (a behaviour appears) is reproduced at any budget;
    a negative one only at the paper's; a failure is decided only at the paper's budget."""
    if passed is None:
        return NO_DATA
    if passed:
        return REPRODUCED if (positive or decided) else INCONCLUSIVE
    return NOT_REPRODUCED if decided else INCONCLUSIVE


def _stats(values):
    v = [float(x) for x in values if x is not None and np.isfinite(x)]
    if not v:
        return None
    return {"mean": float(np.mean(v)), "min": float(np.min(v)), "max": float(np.max(v)),
            "per_seed": v}


def _fmt(s, pct=False):
    if s is None:
        return "n/a"
    f = (lambda x: f"{100 * x:.0f}%") if pct else (lambda x: f"{x:.3g}")
    if s["min"] == s["max"]:
        return f(s["mean"])
    return f"{f(s['mean'])} [{f(s['min'])}, {f(s['max'])}]"


def _decided(recs, env):
    return bool(recs) and all(r["env_steps"] >= paper_steps(env) for r in recs)


def _row(num, section, claim, metric, threshold, measured, passed, decided, positive, cells,
         values=None):
    return {"claim": num, "section": section, "text": claim, "metric": metric,
            "threshold": threshold, "measured": measured, "values": values or {},
            "verdict": verdict(passed, decided, positive), "cells": cells}


def _solve_claim(num, section, text, env, recs, metric_name, fn):
    cell = f"{env}/diayn"
    if not recs:
        return _row(num, section, text, metric_name, f"> {MOST:.0%} of options", "n/a", None, False,
                    True, [cell])
    s = _stats([fn(r) for r in recs])
    k = sorted({len(r["length"]) for r in recs})  # the run's own number of options
    return _row(num, section, text, metric_name, f"> {MOST:.0%} of options",
                f"{_fmt(s, pct=True)} of {' / '.join(map(str, k))} options",
                s["mean"] > MOST, _decided(recs, env), True, [cell], {"share": s})


def claim_hopper(recs):
    text = ("Hopper: most options solve it, with diverse behaviours (\"confident strides forward\", "
            "\"tip-toeing in place\", \"hopping backwards\")")
    metric = (f"share of options that stay up the whole episode; forward / still / backward "
              f"options (|v| > {MOVE_SPEED} m/s moves) among them")
    thr = f"> {MOST:.0%} stay up, and at least one option of each kind"
    if not recs:
        return _row(3, "§IV", text, metric, thr, "n/a", None, False, True, ["hopper/diayn"])
    up = _stats([frac_full_episode(r["length"], r["episode_length"]) for r in recs])
    kinds = [velocity_kinds(r["x_velocity"], np.asarray(r["length"]) >= r["episode_length"])
             for r in recs]
    ks = {k: _stats([d[k] for d in kinds]) for k in ("forward", "still", "backward", "spread")}
    all_kinds = all(ks[k]["mean"] >= 1 for k in ("forward", "still", "backward"))
    measured = (f"{_fmt(up, True)} up; forward {_fmt(ks['forward'])}, still {_fmt(ks['still'])}, "
                f"backward {_fmt(ks['backward'])}; v spread {_fmt(ks['spread'])} m/s")
    return _row(3, "§IV", text, metric, thr, measured, up["mean"] > MOST and all_kinds,
                _decided(recs, "hopper"), True, ["hopper/diayn"], {"up": up, **ks})


def _static_failure(num, env, recs, text):
    metric = ("share of static options; best option's forward velocity; the discriminator's "
              "accuracy on deterministic rollouts; final discriminator loss")
    thr = (f"> {STATIC_MAJORITY:.0%} static, best < {MEANINGFUL_SPEED} m/s, accuracy >= "
           f"{SOLVED_ACC:.0%}")
    cell = f"{env}/diayn"
    if not recs:
        return _row(num, "§IV", text, metric, thr, "n/a", None, False, False, [cell])
    st = _stats([frac_true(r.get("static")) for r in recs])
    best = _stats([best_forward_velocity(r["x_velocity"]) for r in recs])
    acc = _stats([float(np.nanmean(r["disc_acc"])) for r in recs])
    loss = _stats([r["final"].get("disc_loss") for r in recs])
    passed = None if st is None else (st["mean"] > STATIC_MAJORITY and best["mean"] < MEANINGFUL_SPEED
                                      and acc["mean"] >= SOLVED_ACC)
    measured = (f"static {_fmt(st, True)}; best v {_fmt(best)} m/s; accuracy {_fmt(acc, True)}; "
                f"disc loss {_fmt(loss)}")
    return _row(num, "§IV", text, metric, thr, measured, passed, _decided(recs, env), False, [cell],
                {"static": st, "best_velocity": best, "eval_acc": acc, "disc_loss": loss})


def claim_budget_control(recs_fast, recs_ctrl):
    text = ("Control for the budget: is HalfCheetah static because the budget's preset makes fewer "
            "updates per env step than the paper? DIAYN with the same envs and batch at the paper's "
            "1 update per env step")
    metric = "share of static options and best forward velocity, control beside DIAYN"
    thr = "the control is static too (> 50 % static, best < 1 m/s): the paper's effect, not under-training"
    cells = ["halfcheetah/diayn", "halfcheetah/diayn-utd1"]
    if not recs_ctrl:
        return _row("4b", "§IV", text, metric, thr, "n/a", None, False, False, cells)
    st = _stats([frac_true(r.get("static")) for r in recs_ctrl])
    best = _stats([best_forward_velocity(r["x_velocity"]) for r in recs_ctrl])
    st_f = _stats([frac_true(r.get("static")) for r in recs_fast]) if recs_fast else None
    passed = None if st is None else (st["mean"] > STATIC_MAJORITY and best["mean"] < MEANINGFUL_SPEED)
    measured = f"control static {_fmt(st, True)}, best v {_fmt(best)} m/s; DIAYN static {_fmt(st_f, True)}"
    return _row("4b", "§IV", text, metric, thr, measured, passed, _decided(recs_ctrl, "halfcheetah"),
                False, cells, {"static": st, "best_velocity": best, "static_diayn": st_f})


def claim_counts(recs):
    text = ("Of 20 sampled HalfCheetah options, 11 are reachable with no training; 9 end in "
            "unrecoverable states, 6 semi-recoverable, 5 recoverable")
    metric = "the report's classification of all options, scaled to 20"
    thr = f"each share within {COUNT_TOLERANCE:.0%} (4 of 20) of the paper's"
    cell = ["halfcheetah/diayn"]
    recs = [r for r in recs if "recoverability" in r]
    if not recs:
        return _row(6, "suppl.", text, metric, thr, "n/a", None, False, False, cell)
    shares = [recoverability_shares(r["recoverability"], r["reachable_untrained"]) for r in recs]
    st = {k: _stats([s[k] for s in shares]) for k in PAPER_COUNTS_OF_20}
    passed = all(abs(st[k]["mean"] - n / 20) <= COUNT_TOLERANCE for k, n in PAPER_COUNTS_OF_20.items())
    measured = "; ".join(f"{k} {20 * st[k]['mean']:.1f} (paper {n})" for k, n in PAPER_COUNTS_OF_20.items())
    return _row(6, "suppl.", text, metric, thr, measured, passed, _decided(recs, "halfcheetah"), False,
                cell, {k: v for k, v in st.items()})


def claim_maze(by_cell):
    text = ("Campos et al. (§III, §V): DIAYN's skills do not leave the maze's first room (beside VIC "
            "and VALOR)")
    metric = "share of skills whose final state is outside the start room"
    thr = f"DIAYN <= {LEAVE_ROOM_MAX:.0%}"
    env = "maze_square_bottleneck"
    cells = [f"{env}/{a}" for a in ("diayn", "vic", "valor")]
    st = {a: _stats([r.get("frac_outside_start_room") for r in by_cell.get(f"{env}/{a}", [])])
          for a in ("diayn", "vic", "valor")}
    cov = {a: _stats([r.get("coverage_cells") for r in by_cell.get(f"{env}/{a}", [])])
           for a in ("diayn", "vic", "valor")}
    if st["diayn"] is None:
        return _row(7, "§III, §V", text, metric, thr, "n/a", None, False, False, cells)
    measured = "; ".join(f"{a} {_fmt(st[a], True)} ({_fmt(cov[a])} cells)" for a in st)
    return _row(7, "§III, §V", text, metric, thr, measured, st["diayn"]["mean"] <= LEAVE_ROOM_MAX,
                _decided(by_cell[f"{env}/diayn"], env), False, cells, {"outside": st, "cells_visited": cov})


def claim_proposal(by_cell):
    text = ("§V: with a learned prior and option switching, fewer options settle in static or "
            "unrecoverable states than with DIAYN, and the intrinsic reward is lower where they do")
    metric = ("share of static and of unrecoverable options; discriminator accuracy on the static "
              "options' rollouts (what DIAYN's reward log q - log p pays them)")
    thr = "proposal and VIC below DIAYN on both shares, and on the static options' accuracy"
    names = ("diayn", "proposal", "vic")
    cells = [f"halfcheetah/{a}" for a in names]
    # VALOR (fixed prior, no switching: the other design axis) is shown beside them, outside the verdict
    shown = names + (("valor",) if by_cell.get("halfcheetah/valor") else ())
    vals = {}
    for a in shown:
        recs = by_cell.get(f"halfcheetah/{a}", [])
        vals[a] = {
            "static": _stats([frac_true(r.get("static")) for r in recs]),
            "unrecoverable": _stats([recoverability_shares(r["recoverability"])["unrecoverable"]
                                     for r in recs if "recoverability" in r]),
            "static_acc": _stats([mean_where(r["disc_acc"], r["static"]) for r in recs
                                  if r.get("static") is not None]),
        }
    if vals["diayn"]["static"] is None or all(vals[a]["static"] is None for a in names[1:]):
        return _row(8, "§V", text, metric, thr, "n/a", None, False, False, cells, vals)

    def lower(a, k):
        x, y = vals[a][k], vals["diayn"][k]
        if x is None or y is None:
            return x is None and k == "static_acc"  # no static option: nothing is paid there
        return x["mean"] < y["mean"]

    present = [a for a in names[1:] if vals[a]["static"] is not None]
    passed = all(lower(a, k) for a in present for k in ("static", "unrecoverable", "static_acc"))
    measured = "; ".join(f"{a}: static {_fmt(vals[a]['static'], True)}, unrecoverable "
                         f"{_fmt(vals[a]['unrecoverable'], True)}, acc of static "
                         f"{_fmt(vals[a]['static_acc'], True)}" for a in names)
    if "valor" in vals:
        v = vals["valor"]
        measured += (f"; for reference, valor: static {_fmt(v['static'], True)}, unrecoverable "
                     f"{_fmt(v['unrecoverable'], True)}, acc of static {_fmt(v['static_acc'], True)}")
    decided = all(_decided(by_cell.get(c, []), "halfcheetah") for c in cells)
    return _row(8, "§V", text, metric, thr, measured, passed, decided, False, cells, vals)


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
