"""The study: each claim's metric on hand-built data (where it must pass and where it must fail),
and `experiments.study --budget smoke` end to end on the maze cells (table, skip, resume, failure)."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxskills.analysis import claims
from jaxskills.analysis.classify import is_static

# one worker for the module: its smoke study (a module fixture, minutes) is built once
pytestmark = pytest.mark.xdist_group("study_smoke")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
K, T = 10, 1000


def rec(length=T, x_velocity=0.0, static=None, acc=1.0, steps=10_000_000, **kw):
    r = {"episode_length": T, "env_steps": steps, "length": list(np.broadcast_to(length, K)),
         "x_velocity": list(np.broadcast_to(x_velocity, K).astype(float)),
         "return": [0.0] * K, "disc_acc": list(np.broadcast_to(acc, K).astype(float)),
         "final": {"disc_loss": 0.1}}
    if static is not None:
        r["static"] = list(np.broadcast_to(static, K))
        r["reachable_untrained"] = [True] * K
    r.update(kw)
    return r


def row(rows, num):
    return next(r for r in rows if r["claim"] == num)


def test_verdict_rules():
    V = claims.verdict
    assert V(True, False, positive=True) == claims.REPRODUCED  # a behaviour seen early counts
    assert V(True, False, positive=False) == claims.INCONCLUSIVE  # "never appears" needs the full budget
    assert V(True, True, positive=False) == claims.REPRODUCED
    assert V(False, False, positive=True) == claims.INCONCLUSIVE
    assert V(False, True, positive=True) == claims.NOT_REPRODUCED
    assert V(None, True, positive=True) == claims.NO_DATA
    assert V(claims.SPLIT, True, positive=True) == claims.SEEDS_SPLIT
    # a failure seen before the paper's total holds there, and is never called reproduced
    assert V(True, False, positive=False, env_steps=2_000_000, paper_total=10_000_000) == \
        "holds at 2M of 10M env steps"


def test_seed_vote_needs_a_clear_majority():
    assert claims.seed_vote([True, True, False]) is True  # 2 of 3
    assert claims.seed_vote([True, False, False]) is False
    assert claims.seed_vote([True, False]) == claims.SPLIT  # 1 of 2 is no majority
    assert claims.seed_vote([True, True, False, False]) == claims.SPLIT
    assert claims.seed_vote([True, True, True, False]) is True  # 3 of 4
    assert claims.seed_vote([None, None]) is None and claims.seed_vote([None, True]) is True


def test_mean_over_threshold_with_most_seeds_below_is_not_reproduced():
    # MountainCar's cpu-table case: one seed far above 50 % pulls the mean over it
    def mc(n_goal):
        return dict(rec([400] * n_goal + [999] * (K - n_goal), steps=10 ** 6), episode_length=999)
    r = row(claims.evaluate_claims({"mountain_car/diayn": [mc(9), mc(4), mc(4)]}), 2)
    assert r["values"]["share"]["mean"] > claims.MOST
    assert r["verdict"] == claims.NOT_REPRODUCED and r["seed_passes"] == [True, False, False]
    assert "90%, 40%, 40%" in r["measured"] and "passes in 1 of 3 seed(s)" in r["measured"]


def test_pendulum_balancing_vs_falling():
    balancing = claims.evaluate_claims({"inverted_pendulum/diayn": [rec(T, steps=1_000_000)] * 2})
    falling = claims.evaluate_claims({"inverted_pendulum/diayn": [rec(12, steps=1_000_000)] * 2})
    assert row(balancing, 1)["verdict"] == claims.REPRODUCED
    assert row(balancing, 1)["values"]["share"]["mean"] == 1.0
    assert row(falling, 1)["verdict"] == claims.NOT_REPRODUCED
    short = claims.evaluate_claims({"inverted_pendulum/diayn": [rec(12, steps=100_000)]})
    assert row(short, 1)["verdict"] == claims.INCONCLUSIVE


def test_texts_take_their_numbers_from_the_run():
    """A 4-option study speaks of 4 options, never of the paper's 50; the report's untrained
    window is no longer than the run's episode (a 50-step maze: its first 50 steps, not 100)."""
    from types import SimpleNamespace

    from jaxskills.analysis import report

    four = {"length": [T] * 4, "x_velocity": [0.0] * 4, "disc_acc": [1.0] * 4}
    rows = claims.evaluate_claims({f"{e}/diayn": [dict(rec(steps=1_000_000), **four)]
                                   for e in ("inverted_pendulum", "mountain_car")})
    for r in rows:
        assert "50 options" not in " ".join(str(r[k]) for k in ("text", "metric", "threshold", "measured")), r
    assert all(row(rows, n)["measured"].split(";")[0].endswith("of 4 options") for n in (1, 2))
    maze, cheetah = SimpleNamespace(episode_length=50), SimpleNamespace(episode_length=1000)
    assert report.untrained_steps({"untrained_steps": None}, maze) == 50
    assert report.untrained_steps({"untrained_steps": None}, cheetah) == 100
    assert report.untrained_steps({"untrained_steps": 7}, maze) == 7
    o = dict(report.DEFAULTS, untrained_steps=report.untrained_steps(report.DEFAULTS, maze), escape_steps=50)
    c = {"static": 0, "reachable_untrained": 1}
    assert "within its first 50 steps" in report.paper_text(c, 10, o, torso=False, has_esc=False)


def test_mountain_car_goal():
    assert claims.frac_reached_goal([300, 999, 500, 999], 999) == 0.5
    hit = claims.evaluate_claims({"mountain_car/diayn": [dict(rec(400, steps=10 ** 6), episode_length=999)]})
    miss = claims.evaluate_claims({"mountain_car/diayn": [dict(rec(999, steps=10 ** 6), episode_length=999)]})
    assert row(hit, 2)["verdict"] == claims.REPRODUCED and row(miss, 2)["verdict"] == claims.NOT_REPRODUCED


def test_hopper_needs_all_three_kinds():
    v = np.array([1.0, 0.8, 0.0, 0.05, -0.5, -0.9, 1.2, 0.0, 0.3, -0.3])
    diverse = claims.evaluate_claims({"hopper/diayn": [rec(T, v)]})
    assert row(diverse, 3)["verdict"] == claims.REPRODUCED
    assert claims.velocity_kinds(v) == {"forward": 4, "still": 3, "backward": 3, "spread": 2.1}
    forward_only = claims.evaluate_claims({"hopper/diayn": [rec(T, np.abs(v) + 0.5)]})
    assert row(forward_only, 3)["verdict"] == claims.NOT_REPRODUCED
    fallen = claims.evaluate_claims({"hopper/diayn": [rec(30, v)]})
    assert row(fallen, 3)["verdict"] == claims.NOT_REPRODUCED


def _cheetah_traj(moving: bool, rng):
    t = np.arange(T)[:, None]
    base = rng.normal(size=(1, 17))
    if moving:  # a gait: joints oscillate, velocity dims swing
        return base + np.sin(0.3 * t + np.arange(17)) * 1.5
    return base + 0.001 * rng.normal(size=(T, 17))  # a held pose


def test_static_cheetah_vs_moving_cheetah():
    rng = np.random.default_rng(0)
    still = np.array([bool(is_static(_cheetah_traj(False, rng))) for _ in range(K)])
    moving = np.array([bool(is_static(_cheetah_traj(True, rng))) for _ in range(K)])
    assert still.all() and not moving.any()
    held = claims.evaluate_claims({"halfcheetah/diayn": [rec(T, 0.01, still, acc=0.98)] * 3})
    running = claims.evaluate_claims({"halfcheetah/diayn": [rec(T, np.linspace(-1, 6, K), moving)] * 3})
    assert row(held, 4)["verdict"] == claims.REPRODUCED
    assert row(running, 4)["verdict"] == claims.NOT_REPRODUCED
    # static poses the discriminator cannot tell apart are not the paper's finding either
    blind = claims.evaluate_claims({"halfcheetah/diayn": [rec(T, 0.01, still, acc=0.1)]})
    assert row(blind, 4)["verdict"] == claims.NOT_REPRODUCED
    early = claims.evaluate_claims({"halfcheetah/diayn": [rec(T, 0.01, still, steps=2_000_000)]})
    assert row(early, 4)["verdict"] == "holds at 2M of 10M env steps"
    early_moving = claims.evaluate_claims({"halfcheetah/diayn": [rec(T, 3.0, moving, steps=2_000_000)]})
    assert row(early_moving, 4)["verdict"] == claims.INCONCLUSIVE
    ant = claims.evaluate_claims({"ant/diayn": [rec(T, 0.01, still)]})
    assert row(ant, 5)["verdict"] == claims.REPRODUCED


def test_budget_control_row():
    ctrl = claims.evaluate_claims({"halfcheetah/diayn": [rec(T, 0.0, True)],
                                   "halfcheetah/diayn-utd1": [rec(T, 0.0, True)]})
    moved = claims.evaluate_claims({"halfcheetah/diayn": [rec(T, 0.0, True)],
                                    "halfcheetah/diayn-utd1": [rec(T, 3.0, False)]})
    assert row(ctrl, "4b")["verdict"] == claims.REPRODUCED
    assert row(moved, "4b")["verdict"] == claims.NOT_REPRODUCED


def _classes(counts):
    return sum(([c] * n for c, n in counts.items()), [])


def test_beyond_the_paper_rows_compare_metra_and_lsd_with_diayn_without_a_verdict(tmp_path):
    from jaxskills.analysis.study import tables

    v = np.linspace(-3.0, 2.0, K)
    by_cell = {"halfcheetah/diayn": [rec(static=True, coverage_x_cells=3)] * 2,
               "halfcheetah/metra": [rec(x_velocity=v, static=[False] * K, coverage_x_cells=40),
                                     rec(x_velocity=v / 3, static=[True] + [False] * (K - 1), coverage_x_cells=20)],
               "maze_square_bottleneck/lsd": [rec(frac_outside_start_room=0.3, coverage_cells=50)]}
    rows = {r["cell"]: r for r in claims.beyond_paper(by_cell)}
    assert set(rows) == set(by_cell)  # only the cells with data, no verdict
    m = rows["halfcheetah/metra"]["values"]
    assert m["static"]["per_seed"] == [0.0, 0.1] and m["best_abs_velocity"]["per_seed"] == [3.0, 1.0]
    assert m["coverage_x_cells"]["mean"] == 30
    assert rows["halfcheetah/diayn"]["values"]["static"]["mean"] == 1.0
    assert rows["maze_square_bottleneck/lsd"]["measured"]["outside_start_room"] == "30%"
    assert all("verdict" not in r for r in rows.values())
    # the paper's claims do not read them: the same verdicts with or without the new cells
    base = {"halfcheetah/diayn": by_cell["halfcheetah/diayn"]}
    assert [r["verdict"] for r in claims.evaluate_claims(base)] == \
        [r["verdict"] for r in claims.evaluate_claims(by_cell)]
    md = "\n".join(tables._beyond_markdown(claims.beyond_paper(by_cell)))
    assert "## Beyond the paper" in md and "| metra | 2 |" in md and "coverage (x cells)" in md


def test_beyond_the_paper_ant_table_holds_metra_on_the_ant_variants():
    """METRA on the Ant variants (x-y observed, no termination, both) are rows of Ant's table beside
    ant/metra, with the share of options whose episode the termination ended."""
    from jaxskills.analysis.study import matrix, tables
    from jaxskills.envs.brax_env import BRAX_VARIANTS

    assert matrix.ANT_VARIANTS == tuple(BRAX_VARIANTS)
    assert matrix.select("ant") == ["ant/diayn", "ant/metra", "ant/lsd"]  # the seed paper's Ant only
    assert matrix.select("ant_*/metra") == [f"{e}/metra" for e in matrix.ANT_VARIANTS]
    short = np.where(np.arange(K) < 3, 20, T)  # 3 of K options end by termination
    by_cell = {"ant/metra": [rec(length=20, coverage_cells=4)] * 2,
               "ant_noterm/metra": [rec(length=T, coverage_cells=30), rec(length=short, coverage_cells=10)]}
    rows = {r["cell"]: r for r in claims.beyond_paper(by_cell)}
    assert rows["ant/metra"]["values"]["ends_early"]["mean"] == 1.0
    v = rows["ant_noterm/metra"]
    assert v["env"] == "ant" and v["algo"] == "metra, no termination"
    assert v["values"]["ends_early"]["per_seed"] == [0.0, 3 / K] and v["values"]["coverage_cells"]["mean"] == 20
    table = tables._beyond_table(list(rows.values()))
    assert list(table) == ["ant"] and [r[0] for r in table["ant"][1:]] == ["metra", "metra, no termination"]
    assert "ended by termination" in table["ant"][0]


def test_supplementary_counts():
    paper = _classes({"unrecoverable": 9, "semi-recoverable": 6, "recoverable": 5})
    reach = [True] * 11 + [False] * 9
    r = dict(rec(T, 0.0, True), static=[True] * 20, recoverability=paper, reachable_untrained=reach,
             length=[T] * 20, x_velocity=[0.0] * 20, disc_acc=[1.0] * 20)
    assert row(claims.evaluate_claims({"halfcheetah/diayn": [r]}), 6)["verdict"] == claims.REPRODUCED
    r2 = dict(r, recoverability=["recoverable"] * 20)
    assert row(claims.evaluate_claims({"halfcheetah/diayn": [r2]}), 6)["verdict"] == claims.NOT_REPRODUCED


def test_maze_first_room():
    stay = {f"maze_square_bottleneck/{a}": [rec(50, frac_outside_start_room=0.0, steps=10 ** 6)]
            for a in ("diayn", "vic", "valor")}
    leave = {"maze_square_bottleneck/diayn": [rec(50, frac_outside_start_room=0.6, steps=10 ** 6)]}
    early = {"maze_square_bottleneck/diayn": [rec(50, frac_outside_start_room=0.0, steps=60_000)]}
    assert row(claims.evaluate_claims(stay), 7)["verdict"] == claims.REPRODUCED
    assert row(claims.evaluate_claims(leave), 7)["verdict"] == claims.NOT_REPRODUCED
    assert row(claims.evaluate_claims(early), 7)["verdict"] == "holds at 60k of 1M env steps"


def test_proposal_fewer_static_options():
    half = [True] * 5 + [False] * 5
    diayn = dict(rec(T, 0.0, True, acc=1.0), recoverability=["unrecoverable"] * K)
    better = dict(rec(T, 0.0, half, acc=np.r_[[0.3] * 5, [0.9] * 5]),
                  recoverability=["unrecoverable"] * 3 + ["recoverable"] * 7)
    good = claims.evaluate_claims({"halfcheetah/diayn": [diayn], "halfcheetah/proposal": [better],
                                   "halfcheetah/vic": [better]})
    same = claims.evaluate_claims({"halfcheetah/diayn": [diayn], "halfcheetah/proposal": [diayn],
                                   "halfcheetah/vic": [better]})
    assert row(good, 8)["verdict"] == claims.REPRODUCED
    assert row(same, 8)["verdict"] == claims.NOT_REPRODUCED
    # VALOR is shown beside them where it ran, and a static VALOR does not change the verdict
    with_valor = claims.evaluate_claims({"halfcheetah/diayn": [diayn], "halfcheetah/proposal": [better],
                                         "halfcheetah/vic": [better], "halfcheetah/valor": [diayn]})
    assert row(with_valor, 8)["verdict"] == claims.REPRODUCED
    assert "for reference, valor: static 100%" in row(with_valor, 8)["measured"]
    assert "valor" not in row(good, 8)["measured"]
    # where DIAYN has no unrecoverable option, the proposal meets that share by having none either
    safe = dict(diayn, recoverability=["recoverable"] * K)
    fewer_static = dict(better, recoverability=["recoverable"] * K)
    zero = claims.evaluate_claims({"halfcheetah/diayn": [safe], "halfcheetah/proposal": [fewer_static],
                                   "halfcheetah/vic": [fewer_static]})
    assert row(zero, 8)["verdict"] == claims.REPRODUCED
    some = claims.evaluate_claims({"halfcheetah/diayn": [safe], "halfcheetah/proposal": [better],
                                   "halfcheetah/vic": [fewer_static]})
    assert row(some, 8)["verdict"] == claims.NOT_REPRODUCED
    # one of the two designs alone (here at the paper's 10M) cannot reproduce the claim, but it
    # can fail it
    alone = claims.evaluate_claims({"halfcheetah/diayn": [diayn], "halfcheetah/proposal": [better]})
    assert row(alone, 8)["verdict"] == claims.pending(["vic"]) == "inconclusive: vic not run"
    assert "passes in 1 of 1 seed(s)" in row(alone, 8)["measured"]
    fails_alone = claims.evaluate_claims({"halfcheetah/diayn": [diayn], "halfcheetah/proposal": [diayn]})
    assert row(fails_alone, 8)["verdict"] == claims.NOT_REPRODUCED
    # options chained as they are used are shown beside the verdict, which they do not change
    chained = claims.evaluate_claims({"halfcheetah/diayn": [diayn], "halfcheetah/vic": [better],
                                      "halfcheetah/proposal": [dict(diayn, chained_static=0.25)]})
    assert "proposal: static 100%" in row(chained, 8)["measured"]
    assert "chained as trained: static 25% of episodes;" in row(chained, 8)["measured"]
    assert row(chained, 8)["verdict"] == claims.NOT_REPRODUCED
    # a cell whose earlier seeds were analysed without chained rollouts says how many have them
    some_chained = claims.evaluate_claims({"halfcheetah/diayn": [diayn] * 2, "halfcheetah/vic": [better] * 2,
                                           "halfcheetah/proposal": [diayn, dict(diayn, chained_static=0.0)]})
    assert "chained as trained: static 0% of episodes (1 of 2 seeds)" in row(some_chained, 8)["measured"]


def test_bad_input_is_one_line_before_compiling(tmp_path):
    from jaxskills.analysis.study import matrix

    for argv, needle in ((["--budget", "huge"], "invalid choice"), (["--only", "nowhere"], "matches no cell"),
                         (["--set", "not_a_field=1"], "not a Config field"), (["--seeds", "0"], "--seeds"),
                         (["--set", "num_envs=-3"], "num-envs"),
                         (["--only", "halfcheetah/vic-seed2"], "trains seed 2 in halfcheetah/vic itself")):
        full = ["--budget", "smoke", "--out", str(tmp_path / "s")] + argv if argv[0] != "--budget" else \
            argv + ["--out", str(tmp_path / "s")]
        r = subprocess.run([sys.executable, "-m", "experiments.study", *full], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (argv, r.stderr)
        assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, (argv, r.stderr)
        assert not (tmp_path / "s").exists()
    assert matrix.select("hopper") == ["hopper/diayn"]
    assert matrix.select("halfcheetah/vic") == ["halfcheetah/vic"]
    assert "maze_square_bottleneck/valor" in matrix.select("maze*")


def test_a_budget_caps_the_seeds_of_its_costly_cells(tmp_path):
    from jaxskills.analysis.study import matrix

    gpu = matrix.BUDGETS["gpu"]
    made = matrix.make_cells(gpu, str(tmp_path), 3)
    seeds = {c.id: cfg.num_seeds for c, cfg in made}
    assert seeds["halfcheetah/diayn"] == 3 and seeds["maze_square_bottleneck/vic"] == 3
    assert seeds["halfcheetah/proposal"] == 2 and seeds["ant/diayn"] == 3 and seeds["ant/metra"] == 2
    # never fewer than 2 seeds a claim (issue 44), counting a cell's seed parts with it
    joined = {c.id: cfg.num_seeds for c, cfg in made if not c.extends}
    for c, cfg in made:
        if c.extends:
            joined[c.extends] += cfg.num_seeds
    assert min(joined.values()) >= 2 and joined["halfcheetah/diayn-utd1"] == 2, joined
    one = {c.id: cfg.num_seeds for c, cfg in matrix.make_cells(gpu, str(tmp_path), 1)}
    assert set(one.values()) == {1}  # a cap, never more seeds than asked for
    rows, _ = matrix.plan(gpu, matrix.make_cells(gpu, str(tmp_path), 3, "halfcheetah/proposal"))
    assert rows[0]["seeds"] == 2


def test_a_budgets_planning_speed_can_differ_by_env(tmp_path):
    """cpu-full plans HalfCheetah at the peer sizes at its own measured speed, the rest at the
    budget's default: --plan's minutes follow from each env's speed."""
    from jaxskills.analysis.study import matrix

    cf = matrix.BUDGETS["cpu-full"]
    maze = "maze_square_bottleneck"
    assert cf.planning_speed("halfcheetah") < cf.planning_speed(maze) == cf.planning_speed("ant")
    cells = matrix.make_cells(cf, str(tmp_path), 3, f"halfcheetah/proposal,{maze}/metra")
    est = {r["cell"]: r["est_minutes"] for r in matrix.plan(cf, cells)[0]}
    minutes = lambda env, steps, classify: (steps * 3 / cf.planning_speed(env) + cf.compile_seconds  # noqa: E731
                                            + 3 * cf.report_seconds * (3 if classify else 1)) / 60
    assert est["halfcheetah/proposal"] == pytest.approx(minutes("halfcheetah", 2e6, True))
    assert est[f"{maze}/metra"] == pytest.approx(minutes(maze, 1e6, False))
    assert f"halfcheetah {cf.planning_speed('halfcheetah'):,.0f}" in cf.planning_speed_text()
    gpu = matrix.BUDGETS["gpu"]
    assert gpu.planning_speed_text() == "ant 65,000 and elsewhere 40,000 seed-steps/s (0.5x for a cell of one seed)"
    # a seed part trains one seed alone, which on a GPU runs at half the vmapped seeds' sum
    est = {r["cell"]: r for r in matrix.plan(gpu, matrix.make_cells(
        gpu, str(tmp_path / "gpu"), 3, "halfcheetah/vic,halfcheetah/vic-seed2"))[0]}
    assert [est[c]["seeds"] for c in ("halfcheetah/vic", "halfcheetah/vic-seed2")] == [2, 1]
    assert est["halfcheetah/vic-seed2"]["est_minutes"] == pytest.approx(
        (1e7 / (0.5 * 40_000) + gpu.compile_seconds + 3 * gpu.report_seconds) / 60)
    # the 8x-updates control is planned at its benchmark's speed (not the rule's 5k), an Ant
    # variant at Ant's
    est = {r["cell"]: r for r in matrix.plan(gpu, matrix.make_cells(
        gpu, str(tmp_path / "gpu"), 3, "halfcheetah/diayn-utd1,ant_xy/metra"))[0]}
    assert est["halfcheetah/diayn-utd1"]["speed_from"] == "benchmark"
    assert est["halfcheetah/diayn-utd1"]["est_minutes"] == pytest.approx(
        (1e7 / 6_500 + gpu.compile_seconds + 3 * gpu.report_seconds) / 60)
    assert est["ant_xy/metra"]["est_minutes"] == pytest.approx(
        (2e7 / 65_000 + gpu.compile_seconds + 2 * 3 * gpu.report_seconds) / 60)


def test_every_budget_draws_a_legible_skills_figure():
    """The table's skills figure is the report's skills.png, shrunk to 900 px by the export: every
    budget's report draws a bounded number of skill rows (row_skills 0 would draw all 50)."""
    from jaxskills.analysis.study import matrix

    for b in matrix.BUDGETS.values():
        assert 1 <= b.report.get("row_skills", 0) <= 10, b.name


def test_a_cell_whose_report_failed_is_analysed_again(tmp_path):
    """A finished cell counts as analysed only where every seed's report ran: one that failed
    (a bug in the report, say) is redone by the next run of the study."""
    from jaxskills.analysis.study import matrix

    cell, _ = matrix.make_cells(matrix.BUDGETS["smoke"], str(tmp_path), 1, "mountain_car")[0]
    os.makedirs(cell.run_dir)
    for name, obj in (("run_info.json", {"sessions": [{"status": "finished"}]}), ("eval.json", {})):
        matrix.write_json(os.path.join(cell.run_dir, name), obj)
    with open(os.path.join(cell.run_dir, "metrics.jsonl"), "w") as f:
        f.write(json.dumps({"env_steps": 160}) + "\n")
    assert matrix.cell_state(cell) == "trained"
    os.makedirs(tmp_path / "analysis")
    path = tmp_path / "analysis" / f"{cell.slug}.json"
    matrix.write_json(str(path), {"env_steps": 160, "report_errors": {"0": "ConcretizationTypeError: ..."}})
    assert matrix.cell_state(cell) == "trained"
    matrix.write_json(str(path), {"env_steps": 160, "report_errors": {}})
    assert matrix.cell_state(cell) == "analysed"


def test_analysis_stops_before_a_seed_that_would_pass_the_deadline_and_resumes(tmp_path, monkeypatch):
    """--max-minutes stops a cell's analysis between seeds, where the time left is shorter than
    the longest seed so far, keeping the seeds done; the next call analyses only the rest and the
    seed whose report failed."""
    from jaxskills.analysis import claims, report
    from jaxskills.analysis.study import matrix, runner

    budget = matrix.BUDGETS["smoke"]
    cell, cfg = matrix.make_cells(budget, str(tmp_path), 3, "mountain_car")[0]
    os.makedirs(cell.run_dir)
    per_seed = [{"length": [1], "x_velocity": [0.0], "return": [0.0], "disc_acc": [1.0]}] * 3
    matrix.write_json(os.path.join(cell.run_dir, "eval.json"), {"per_seed": per_seed})
    matrix.write_json(os.path.join(cell.run_dir, "run_info.json"), {"sessions": [{"status": "finished"}]})
    with open(os.path.join(cell.run_dir, "metrics.jsonl"), "w") as f:
        f.write(json.dumps({"env_steps": 160}) + "\n")
    reported = []

    def fake_report(run_dir, seed_index, **kw):
        reported.append(seed_index)
        time.sleep(0.3)
        if len(reported) == 1:
            raise RuntimeError("a report that fails once")

    monkeypatch.setattr(report, "make_report", fake_report)
    monkeypatch.setattr(claims, "seed_record", lambda summary, ev, rows, i, *a: {"seed": i})
    logged = []
    # seed 2 runs (no estimate yet) and takes 0.3 s: 0.2 s are left, too few for another
    assert runner.analyse_cell(cell, cfg, budget, str(tmp_path / "img"), logged.append,
                               deadline=time.time() + 0.5) is None
    assert reported == [2] and matrix.cell_state(cell) == "trained"
    assert any("stopping mountain_car/diayn's analysis before seed 1" in line for line in logged), logged
    assert "RuntimeError" in matrix.read_json(runner.analysis_path(cell))["report_errors"]["2"]
    done = runner.analyse_cell(cell, cfg, budget, str(tmp_path / "img"), logged.append)
    assert reported == [2, 2, 1, 0] and done["records"] == [{"seed": 0}, {"seed": 1}, {"seed": 2}]
    assert done["report_errors"] == {} and done["pending"] == []
    assert matrix.cell_state(cell) == "analysed"


def test_the_deadline_stops_a_cell_in_training_but_lets_its_evaluation_finish(tmp_path):
    """--max-minutes interrupts a training child at its next checkpoint; one that has trained all
    its env steps is evaluating, and stopping it there would cost the next call a compile for
    the evaluation alone, so it is left to finish."""
    import signal
    import subprocess

    from jaxskills.analysis.study import matrix, runner

    cell, cfg = matrix.make_cells(matrix.BUDGETS["smoke"], str(tmp_path), 1, "mountain_car")[0]
    os.makedirs(cell.run_dir)
    for step, signalled in ((cfg.total_steps, False), (cfg.total_steps // 2, True)):
        with open(os.path.join(cell.run_dir, "metrics.jsonl"), "w") as f:
            f.write(json.dumps({"env_steps": step, "steps_per_sec": 100.0}) + "\n")
        # the child sets Python's SIGINT handler itself, as a study's children get it (run_study
        # resets an ignored SIGINT before it starts them): a pytest-xdist worker ignores SIGINT
        child = subprocess.Popen([sys.executable, "-c", "import signal, time; "
                                  "signal.signal(signal.SIGINT, signal.default_int_handler); "
                                  "print('ready', flush=True); time.sleep(60)"],
                                 start_new_session=True, stdout=subprocess.PIPE, text=True)
        assert child.stdout.readline() == "ready\n"  # its handler set: a SIGINT is a KeyboardInterrupt now
        logged = []
        try:
            runner._poll(child, cell, cfg, time.time() - 1, False, logged.append, True, time.time())
            try:
                rc = child.wait(timeout=30 if signalled else 1)
            except subprocess.TimeoutExpired:
                rc = None
        finally:
            child.kill()
            child.wait()
            child.stdout.close()
        assert (rc == -signal.SIGINT) == signalled and (rc is None) == (not signalled), (step, rc)
        assert ("letting its evaluation finish" in logged[0]) == (not signalled), logged


def test_a_seed_parts_training_curves_join_its_cells_line(tmp_path, monkeypatch):
    """The dynamics figure draws a seed part (halfcheetah/proposal-seed2) in its cell's line, the
    mean and band over all the seeds, not as a line of its own."""
    from jaxskills.analysis import plots
    from jaxskills.analysis.study import matrix, tables

    cells = [c for c, _ in matrix.make_cells(matrix.BUDGETS["gpu"], str(tmp_path), 3,
                                             "halfcheetah/diayn,halfcheetah/proposal,halfcheetah/proposal-seed2")]
    rows = {"halfcheetah/diayn": [{"env_steps": s, "disc_acc_seeds": [0.5, 0.7, 0.9]} for s in (100, 200)],
            "halfcheetah/proposal": [{"env_steps": s, "disc_acc": 0.4, "disc_acc_seeds": [0.2, 0.6]} for s in (100, 200)],
            "halfcheetah/proposal-seed2": [{"env_steps": 100, "disc_acc": 0.9}]}
    for c in cells:
        os.makedirs(c.run_dir)
        with open(os.path.join(c.run_dir, "metrics.jsonl"), "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in rows[c.id])
    drawn = {}
    monkeypatch.setattr(plots, "band_figure", lambda series, *a, **k: drawn.update(series))
    tables.dynamics_figure("halfcheetah", cells, str(tmp_path / "d.png"))
    assert list(drawn) == ["diayn", "proposal"]
    assert [r["disc_acc_seeds"] for r in drawn["proposal"]] == [[0.2, 0.6, 0.9], [0.2, 0.6]]
    assert drawn["diayn"] == rows["halfcheetah/diayn"]


def test_the_study_page_shows_every_analysed_cells_skills(tmp_path):
    """The frames of every cell with a skills figure are on the study page, not DIAYN's alone:
    claim 8 is read from the proposal's and VIC's."""
    from jaxskills.analysis.study import matrix, tables

    budget = matrix.BUDGETS["smoke"]
    cells = matrix.make_cells(budget, str(tmp_path), 1, "maze_square_bottleneck")
    os.makedirs(tmp_path / "img")
    for c, _ in cells:
        os.makedirs(c.run_dir)
        with open(os.path.join(c.run_dir, "metrics.jsonl"), "w") as f:
            for step in (100, 200):
                f.write(json.dumps({"env_steps": step, "disc_acc": 0.5, "x_speed": 0.1}) + "\n")
        (tmp_path / "img" / f"skills_{c.slug}.png").write_bytes(b"")
    study = tables.write_outputs(budget, cells, str(tmp_path), 1)
    shown = set(study["figures"]["maze_square_bottleneck"])
    assert {f"img/skills_{c.slug}.png" for c, _ in cells} <= shown and len(cells) > 2, shown
    md = (tmp_path / "study.md").read_text()
    assert "![skills_maze_square_bottleneck__vic](img/skills_maze_square_bottleneck__vic.png)" in md


def test_a_capped_cells_further_seed_trains_as_its_own_cell_and_joins_its_claims(tmp_path):
    """The gpu budget caps halfcheetah/vic at 2 seeds (3 do not fit one device session): its seed
    2 is the cell halfcheetah/vic-seed2 (one seed, seed 2), whose records follow the cell's own
    in the claims, so claim 8 pairs 3 seeds. Where the cell trains 3 seeds itself (the cpu
    budget), or the study has 2, there is no such part."""
    from jaxskills.analysis.study import matrix, tables

    gpu = matrix.BUDGETS["gpu"]
    cells = {c.id: (c, cfg) for c, cfg in matrix.make_cells(gpu, str(tmp_path), 3, "halfcheetah/*")}
    part, cfg = cells["halfcheetah/vic-seed2"]
    assert part.extends == "halfcheetah/vic" and (cfg.seed, cfg.num_seeds) == (2, 1)
    assert (cells["halfcheetah/vic"][1].seed, cells["halfcheetah/vic"][1].num_seeds) == (0, 2)
    assert cfg.algo == "vic" and cfg.total_steps == cells["halfcheetah/vic"][1].total_steps
    assert "halfcheetah/proposal-seed2" in cells and "halfcheetah/diayn-seed2" not in cells
    # the control (8x the updates) trains one seed a cell at this budget: its seed 1 is a part
    ctrl, ctrl_cfg = cells["halfcheetah/diayn-utd1-seed1"]
    assert ctrl.extends == "halfcheetah/diayn-utd1" and (ctrl_cfg.seed, ctrl_cfg.num_seeds, ctrl_cfg.utd) == (1, 1, 1.0)
    assert cells["halfcheetah/diayn-utd1"][1].num_seeds == 1
    for budget, seeds in ((matrix.BUDGETS["cpu"], 3), (gpu, 2)):
        ids = [c.id for c, _ in matrix.make_cells(budget, str(tmp_path / budget.name), seeds)]
        assert [i for i in ids if "-seed" in i] == ([] if budget.name == "cpu" else ["halfcheetah/diayn-utd1-seed1"]), ids
        with pytest.raises(matrix.StudyError, match="halfcheetah/vic-seed2: the .* budget at --seeds"):
            matrix.make_cells(budget, str(tmp_path / budget.name), seeds, "halfcheetah/vic-seed2")
    # the records: DIAYN static in 3 seeds; VIC passes in seeds 0 and 2, the proposal in all
    half = [True] * 5 + [False] * 5
    diayn = dict(rec(T, 0.0, True, acc=1.0), recoverability=["recoverable"] * K)
    good = dict(rec(T, 0.0, half, acc=np.r_[[0.3] * 5, [0.9] * 5]), recoverability=["recoverable"] * K)
    recs = {"halfcheetah/diayn": [diayn] * 3, "halfcheetah/proposal": [good] * 2, "halfcheetah/proposal-seed2": [good],
            "halfcheetah/vic": [good, diayn], "halfcheetah/vic-seed2": [good]}
    for cid, r in recs.items():
        c = cells[cid][0]
        os.makedirs(c.run_dir)
        matrix.write_json(os.path.join(c.run_dir, "run_info.json"), {"sessions": [{"status": "finished"}]})
        matrix.write_json(os.path.join(c.run_dir, "eval.json"), {})
        with open(os.path.join(c.run_dir, "metrics.jsonl"), "w") as f:
            f.write(json.dumps({"env_steps": 160}) + "\n")
        os.makedirs(os.path.dirname(matrix.analysis_path(c)), exist_ok=True)
        matrix.write_json(matrix.analysis_path(c), {"env_steps": 160, "records": r, "report_errors": {}})
    study = tables.build_tables(gpu, list(cells.values()), str(tmp_path), 3, "abc")
    assert len(study["per_cell"]["halfcheetah/vic"]) == 3 and "halfcheetah/vic-seed2" not in study["per_cell"]
    r8 = row(study["claims"], 8)
    assert "passes in 2 of 3 seed(s)" in r8["measured"] and r8["verdict"] == claims.REPRODUCED, r8
    states = {c["cell"]: c["state"] for c in study["cells"]}
    assert states["halfcheetah/vic-seed2"] == "analysed"  # listed as a cell of its own


def test_x_speed_is_the_mean_step_length_of_the_interval():
    """The training metric behind the dynamics figure's last panel: mean |x velocity| per env step
    (the point maze moves at most 0.95 a step; random actions move it)."""
    from jaxskills.train.config import make_config
    from jaxskills.train.loop import train

    cfg = make_config("demo", "maze_open", num_envs=4, num_skills=4, batch_size=16, buffer_size=400,
                      min_replay=16, log_every=40, hidden=(8, 8), disc_hidden=(8, 8), total_steps=120,
                      random_steps=120)
    rows = train(cfg, None, quiet=True, evaluate=False)[2]
    assert rows and all(0.05 < r["x_speed"] <= 0.95 for r in rows), [r.get("x_speed") for r in rows]


# --- end to end ------------------------------------------------------------------------------
CELLS = "maze_square_bottleneck/diayn,maze_square_bottleneck/vic,mountain_car,maze_square_bottleneck/metra"


def _study(out, *extra, env=None, **kw):
    return subprocess.Popen([sys.executable, "-m", "experiments.study", "--budget", "smoke", "--seeds", "2",
                             "--out", str(out), "--quiet", *extra], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _sessions(run_dir):
    with open(os.path.join(run_dir, "run_info.json")) as f:
        return json.load(f)["sessions"]


def _read(path):
    return json.loads(path.read_text()) if path.exists() else None


def _strict(path):
    def bad(c):
        raise ValueError(f"{path}: non-strict JSON constant {c}")
    with open(path) as f:
        return json.loads(f.read(), parse_constant=bad)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """Run 1 is stopped by SIGTERM mid-training; run 1b finishes training it and is interrupted
    in its analysis; run 2 analyses it, runs the others, one of which crashes; run 3 skips what is
    finished."""
    out = tmp_path_factory.mktemp("study") / "smoke"
    diayn = out / "runs" / "maze_square_bottleneck__diayn"
    env = {**os.environ, "JAXSKILLS_PACE_S": "1.5"}  # a pause per interval, to interrupt between them
    # started with SIGINT ignored, as a background job of a script is; SIGTERM stops it as SIGINT
    # does (the training child writes its checkpoint and the study exits 130), through the SIGINT
    # handler the study puts back
    ignore = lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)  # noqa: E731
    p = _study(out, "--only", "maze_square_bottleneck/diayn", "--set", "total_steps=400", env=env,
               preexec_fn=ignore)
    t0 = time.time()
    while not (diayn / "metrics.jsonl").exists() and time.time() - t0 < 600 and p.poll() is None:
        time.sleep(0.2)
    p.send_signal(signal.SIGTERM)
    first = p.communicate(timeout=600)
    first_table = _read(out / "study.json")
    # the same cell again: it finishes training, and SIGINT arrives while the study analyses it
    q = _study(out, "--only", "maze_square_bottleneck/diayn", "--set", "total_steps=400")
    said = []
    for line in q.stderr:
        said.append(line)
        if "analysing maze_square_bottleneck/diayn" in line:
            q.send_signal(signal.SIGINT)
            break
    in_analysis = (q.communicate(timeout=600)[1], "".join(said))
    analysis_after_sigint = _read(out / "analysis" / "maze_square_bottleneck__diayn.json")
    # a crashing cell: its run dir holds a config that cannot be read
    vic = out / "runs" / "maze_square_bottleneck__vic"
    vic.mkdir(parents=True)
    (vic / "config.json").write_text("{not json")
    second = _study(out, "--only", CELLS, "--set", "total_steps=400").communicate(timeout=1200)
    sessions_after_2 = _sessions(diayn)
    third = _study(out, "--only", CELLS, "--set", "total_steps=400")
    third_out = third.communicate(timeout=600)
    return {"out": out, "first_rc": p.returncode, "first": first, "first_table": first_table,
            "second": second, "third": third_out,
            "analysis_rc": q.returncode, "analysis_err": "".join(in_analysis[::-1]),
            "analysis_after_sigint": analysis_after_sigint,
            "third_rc": third.returncode, "sessions_after_2": sessions_after_2}


def test_smoke_interrupt_then_resume(smoke):
    assert smoke["first_rc"] == 130, smoke["first"][1][-2000:]
    # the stopped study wrote its table: an export after the stop sees the cell as it stands
    states = {c["cell"]: c["state"] for c in (smoke["first_table"] or {}).get("cells", [])}
    assert states.get("maze_square_bottleneck/diayn") == "partial", smoke["first_table"]
    s = _sessions(smoke["out"] / "runs" / "maze_square_bottleneck__diayn")
    assert s[0]["status"] == "interrupted" and s[0]["end_step"] > 0
    assert s[1]["start_step"] == s[0]["end_step"] and s[1]["status"] == "finished"
    with open(smoke["out"] / "runs" / "maze_square_bottleneck__diayn" / "metrics.jsonl") as f:
        steps = [json.loads(line)["env_steps"] for line in f]
    assert steps == sorted(set(steps)) and steps[-1] >= 400  # (past the fill-up: whole intervals)


def test_smoke_interrupt_in_analysis_exits_130_and_the_rerun_goes_on_at_the_next_seed(smoke):
    """SIGINT while the study analyses a cell (JAX, the renderer and matplotlib in its own
    process): it stops between seeds with exit 130, not a crash, keeping the seed it analysed (seed
    1; seed 0 comes last), and the next run analyses only the seed left."""
    err = smoke["analysis_err"]
    assert smoke["analysis_rc"] == 130, (smoke["analysis_rc"], err[-2000:])
    assert "stopping after this seed's analysis" in err and "interrupted" in err and "Traceback" not in err, err
    kept = smoke["analysis_after_sigint"]
    assert kept and kept["pending"] == [0] and kept["records"][1] and kept["records"][0] is None, kept
    study = _strict(smoke["out"] / "study.json")
    assert {c["cell"]: c["state"] for c in study["cells"]}["maze_square_bottleneck/diayn"] == "analysed"
    second = smoke["second"][1]
    assert "analysing maze_square_bottleneck/diayn: 2 seed(s) (1 kept from an analysis cut short)" in second
    assert "analysed maze_square_bottleneck/diayn seed 0" in second
    assert "analysed maze_square_bottleneck/diayn seed 1" not in second, second


def test_smoke_failed_cell_is_reported_and_others_run(smoke):
    study = _strict(smoke["out"] / "study.json")
    cells = {c["cell"]: c for c in study["cells"]}
    assert cells["maze_square_bottleneck/vic"]["state"] == "failed"
    assert cells["maze_square_bottleneck/vic"]["reason"]
    assert cells["mountain_car/diayn"]["state"] == "analysed"
    assert cells["maze_square_bottleneck/diayn"]["state"] == "analysed"
    assert cells["hopper/diayn"]["state"] == "skipped"  # not in the smoke budget (pure-JAX cells only)
    assert cells["maze_square_bottleneck/valor"]["state"] == "new"
    md = (smoke["out"] / "study.md").read_text()
    assert "| maze_square_bottleneck/vic | failed |" in md


def test_smoke_beyond_the_paper_row_reads_metras_run_dir(smoke):
    study = _strict(smoke["out"] / "study.json")
    rows = {r["cell"]: r for r in study["beyond"]}
    assert set(rows) == {"maze_square_bottleneck/diayn", "maze_square_bottleneck/metra"}
    ev = _strict(smoke["out"] / "runs" / "maze_square_bottleneck__metra" / "eval.json")
    got = rows["maze_square_bottleneck/metra"]["values"]
    assert got["coverage_cells"]["per_seed"] == pytest.approx([p["coverage_cells"] for p in ev["per_seed"]])
    assert got["outside_start_room"]["per_seed"] == pytest.approx(
        [p["frac_outside_start_room"] for p in ev["per_seed"]])
    assert "## Beyond the paper" in (smoke["out"] / "study.md").read_text()
    assert all("metra" not in c for r in study["claims"] for c in r["cells"])  # outside the verdicts


def test_smoke_verdicts_come_from_the_run_dirs(smoke):
    study = _strict(smoke["out"] / "study.json")
    r7 = row(study["claims"], 7)
    assert r7["verdict"] == claims.INCONCLUSIVE  # 400 env steps decide nothing
    run = smoke["out"] / "runs" / "maze_square_bottleneck__diayn"
    ev = _strict(run / "eval.json")
    want = [p["frac_outside_start_room"] for p in ev["per_seed"]]
    assert r7["values"]["outside"]["diayn"]["per_seed"] == pytest.approx(want)
    r2 = row(study["claims"], 2)
    mc = _strict(smoke["out"] / "runs" / "mountain_car__diayn" / "eval.json")
    want = [claims.frac_reached_goal(p["length"], 40) for p in mc["per_seed"]]
    assert r2["values"]["share"]["per_seed"] == pytest.approx(want)
    for r in study["claims"]:
        if r["claim"] not in (2, 7):
            assert r["verdict"] == claims.NO_DATA, r  # only the maze and MountainCar ran
    page = (smoke["out"] / "study.html").read_text()
    assert "data:image/png;base64," in page
    assert (smoke["out"] / "img" / "dynamics_maze_square_bottleneck.png").exists()


def test_smoke_rerun_skips_finished_cells(smoke):
    assert smoke["third_rc"] == 0, smoke["third"][1][-2000:]
    assert _sessions(smoke["out"] / "runs" / "maze_square_bottleneck__diayn") == smoke["sessions_after_2"]
    assert len(_sessions(smoke["out"] / "runs" / "mountain_car__diayn")) == 1


def test_smoke_export_copies_the_table_and_small_figures(smoke, tmp_path):
    from PIL import Image

    from jaxskills.analysis.study import tables

    files = tables.export(str(smoke["out"]), str(tmp_path / "docs"), max_px=300)
    names = {os.path.relpath(f, tmp_path / "docs") for f in files}
    assert {"study.md", "study.json"} <= names and any(n.startswith("img/dynamics_") for n in names)
    for f in files:
        if f.endswith(".png"):
            assert max(Image.open(f).size) <= 300 and Image.open(f).mode == "P"  # 256 colours
    assert _strict(tmp_path / "docs" / "study.json") == _strict(smoke["out"] / "study.json")
    # no link to a report that stays behind in the study dir
    md = (tmp_path / "docs" / "study.md").read_text()
    assert "](runs/" in (smoke["out"] / "study.md").read_text() and "](runs/" not in md
    assert "`runs/maze_square_bottleneck__diayn/report.html` (study dir)" in md


def test_smoke_export_carries_finished_cells_to_a_new_study_dir(smoke, tmp_path):
    """A study continued on another machine from a committed export (no checkpoints): its
    analysed cells count as analysed there (nothing trained or analysed again, the same claims),
    and an export of other settings is refused in one line."""
    from jaxskills.analysis.study import tables

    docs = tmp_path / "docs"
    tables.export(str(smoke["out"]), str(docs), max_px=300)
    assert (docs / "cells" / "mountain_car__diayn" / "metrics.jsonl").exists()
    assert not (docs / "cells" / "maze_square_bottleneck__vic").exists()  # failed: not carried
    assert not list(docs.rglob("checkpoints"))
    new = tmp_path / "elsewhere"
    # --plan counts what the run would carry as done and writes nothing
    plan = subprocess.run([sys.executable, "-m", "experiments.study", "--budget", "smoke", "--seeds", "2",
                           "--out", str(new), "--set", "total_steps=400", "--continue-from", str(docs), "--plan"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert plan.returncode == 0, plan.stderr[-2000:]
    states = {ln.split()[0]: ln for ln in plan.stdout.splitlines() if ln.startswith(("mountain_car/", "maze_"))}
    assert "analysed (carried from" in states["mountain_car/diayn"], plan.stdout
    assert "carried" not in states["maze_square_bottleneck/vic"]  # failed in the export: trained again
    assert not new.exists()
    p = _study(new, "--only", "mountain_car,maze_square_bottleneck/diayn", "--set", "total_steps=400",
               "--continue-from", str(docs))
    _, err = p.communicate(timeout=600)
    assert p.returncode == 0, err[-2000:]
    # carried: every analysed cell of the export (the maze's diayn and metra, MountainCar)
    assert "carried 3 analysed cell(s)" in err and "analysing" not in err and "seed(s) x" not in err, err
    got, want = _strict(new / "study.json"), _strict(smoke["out"] / "study.json")
    cells = {c["cell"]: c["state"] for c in got["cells"]}
    assert cells["mountain_car/diayn"] == cells["maze_square_bottleneck/diayn"] == "analysed"
    assert got["claims"] == want["claims"]
    assert "`" + want["trained_on"][0] + "`" in (new / "study.md").read_text()  # each cell's commit
    q = _study(tmp_path / "other", "--continue-from", str(docs))  # no --set: other settings
    _, err = q.communicate(timeout=120)
    assert q.returncode == 2 and "--continue-from" in err and len(err.strip().splitlines()) == 1, err


def test_smoke_rejudge_an_export_keeps_its_claims_and_names_the_reports_in_the_study_dir(smoke, tmp_path):
    """--rejudge on an export (no reports beside it) and on the study dir itself: the same claims
    (nothing changed in claims.py since they were judged), the commit it judged on, the
    beyond-the-paper section; report links only where the report is beside the table."""
    from jaxskills.analysis.study import tables

    docs = tmp_path / "docs"
    tables.export(str(smoke["out"]), str(docs), max_px=300)
    want = _strict(smoke["out"] / "study.json")
    p = subprocess.run([sys.executable, "-m", "experiments.study", "--rejudge", str(docs)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    got = _strict(docs / "study.json")
    assert got["claims"] == want["claims"] and got["judged_on"]
    md = (docs / "study.md").read_text()
    assert "claims judged on `" + got["judged_on"] + "`" in md
    assert "## Beyond the paper" in md and "| metra |" in md
    assert "[report](runs/" not in md and "report.html` (study dir)" in md
    study_dir = tmp_path / "study"
    shutil.copytree(smoke["out"], study_dir)
    assert tables.rejudge(str(study_dir))["claims"] == want["claims"]
    reports = [c for c in want["cells"] if c.get("report")]
    assert reports and "[report](" + reports[0]["report"] + ")" in (study_dir / "study.md").read_text()


def _hashes(root):
    import hashlib

    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("name", ["study_spec.json", "study.json", "analysis/mountain_car__diayn.json",
                                  "runs/mountain_car__diayn/run_info.json"])
def test_smoke_a_corrupt_study_file_is_one_line_or_redone(smoke, tmp_path, name):
    """Each file of a study dir corrupted in turn, then the study run again: a one-line refusal
    with nothing changed, or the same table; every other cell's files keep their bytes."""
    out = tmp_path / "s"
    shutil.copytree(smoke["out"], out)
    (out / name).write_text("{garbage")
    keep = {k: v for k, v in _hashes(out / "runs" / "maze_square_bottleneck__diayn").items() if k != "report.html"}
    before = _hashes(out)
    p = _study(out, "--only", "mountain_car,maze_square_bottleneck/diayn", "--set", "total_steps=400")
    _, err = p.communicate(timeout=900)
    if name == "study_spec.json":
        assert p.returncode == 2 and len(err.strip().splitlines()) == 1 and "study_spec.json: unreadable" in err, err
        assert _hashes(out) == before
        return
    assert p.returncode == 0 and "Traceback" not in err, err[-2000:]
    after = _hashes(out / "runs" / "maze_square_bottleneck__diayn")
    assert {k: after.get(k) for k in keep} == keep
    study = _strict(out / "study.json")
    cells = {c["cell"]: c for c in study["cells"]}
    if name.endswith("run_info.json"):  # not a run's record: the cell refused in one line, its files kept
        assert cells["mountain_car/diayn"]["state"] == "failed"
        assert "not a run's record" in cells["mountain_car/diayn"]["reason"]
        assert (out / name).read_text() == "{garbage"
        assert _hashes(out / "runs" / "mountain_car__diayn") == {
            k[len("runs/mountain_car__diayn/"):]: v for k, v in before.items() if k.startswith("runs/mountain_car__diayn/")}
    else:  # the table written again, or the cell analysed again: the same claims
        assert cells["mountain_car/diayn"]["state"] == "analysed"
        assert study["claims"] == _strict(smoke["out"] / "study.json")["claims"]


def test_smoke_study_page_in_headless_chromium(smoke, tmp_path):
    """study.html loads offline in a real browser: every figure decodes, the table renders."""
    from tests.test_analysis import CHROMIUM, _chromium, _loaded

    if not os.path.exists(CHROMIUM):
        pytest.skip("needs /usr/bin/chromium (apt-get install -y chromium)")
    page = str(smoke["out"] / "study.html")
    n = open(page, encoding="utf-8").read().count("<img")
    assert n >= 2 and _loaded(page, tmp_path) == (n, n)
    shot = tmp_path / "shot.png"
    _chromium(f"file://{os.path.abspath(page)}", tmp_path, f"--screenshot={shot}", "--window-size=1200,1600")
    assert shot.exists() and os.path.getsize(shot) > 1000
