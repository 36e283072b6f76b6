"""The study's plan: the matrix of cells, the budgets, each cell's Config and its state on disk.

A cell is an ordinary run dir (`OUT/runs/<env>__<algo>/`) with its seeds vmapped in one program
(`--num-seeds`); OUT/study_spec.json holds the settings a study was started with, so that a
rerun with other settings is refused rather than mixed in.
"""
from __future__ import annotations

import dataclasses
import fnmatch
import json
import os

from jaxskills import jsonio
from jaxskills.jsonio import read_json
from jaxskills.train.rundir import last_step, sessions

# --- the matrix --------------------------------------------------------------------------------
# (cell id, env, algo, overrides of the budget's preset). "diayn-utd1" is the control for the
# budget: the budget's envs and batch but the paper's one update per env step.
DIAYN_ENVS = ("inverted_pendulum", "mountain_car", "hopper", "halfcheetah", "ant")
MAZE = "maze_square_bottleneck"
ANT_VARIANTS = ("ant_xy", "ant_noterm", "ant_xy_noterm")  # envs.brax_env.BRAX_VARIANTS
BASE_ENV = {e: "ant" for e in ANT_VARIANTS}  # whose planning speed a variant has
# Cheapest first, so that a study cut short has decided what it could.
MATRIX = ([(f"{MAZE}/{a}", MAZE, a, {"num_skills": 10}) for a in ("diayn", "vic", "valor")]  # EDL's 10
          + [(f"{e}/diayn", e, "diayn", {}) for e in DIAYN_ENVS[:4]]
          + [(f"halfcheetah/{a}", "halfcheetah", a, {}) for a in ("proposal", "vic")]
          + [("ant/diayn", "ant", "diayn", {}), ("halfcheetah/valor", "halfcheetah", "valor", {}),
             ("halfcheetah/diayn-utd1", "halfcheetah", "diayn", {"utd": 1.0})]
          # beyond the paper (claims.beyond_paper, no verdict): METRA and LSD beside DIAYN, with
          # METRA's discrete skill count on HalfCheetah (16; its Ant uses 2-D continuous skills)
          + [(f"{MAZE}/{a}", MAZE, a, {"num_skills": 10}) for a in ("metra", "lsd")]
          + [(f"{e}/{a}", e, a, {"num_skills": 16}) for e in ("halfcheetah", "ant") for a in ("metra", "lsd")]
          # and METRA on the Ant with its own Ant's x-y observation, no termination, or both
          + [(f"{e}/metra", e, "metra", {"num_skills": 16}) for e in ANT_VARIANTS])
# A cell's further seed trained as a cell of its own, "<cell>-seed<N>" (seed N, one seed), where
# the budget caps the cell below N + 1 seeds: a cell whose seeds do not fit one machine session
# together gets its third seed (or, for the 8x-updates control, its second) in another. Its
# records join the cell's in the claims (seed N after the cell's own 0..N-1); elsewhere the cell
# trains seed N itself and the part is left out.
SEED_PARTS = (("halfcheetah/proposal", 2), ("halfcheetah/vic", 2), ("halfcheetah/diayn-utd1", 1))
MATRIX += [(f"{cid}-seed{n}", env, algo, {**ov, "seed": n, "num_seeds": 1})
           for base, n in SEED_PARTS for cid, env, algo, ov in MATRIX if cid == base]
_PARTS = {f"{base}-seed{n}": (base, n) for base, n in SEED_PARTS}
# cells whose claims need the recoverability classification (the escape tests of the report)
CLASSIFY_ENVS = ("halfcheetah", "ant") + ANT_VARIANTS


@dataclasses.dataclass(frozen=True)
class Budget:
    """How long each cell trains and with which preset; `deviations` are written into the table."""
    name: str
    preset: str
    steps: dict  # env -> env steps per seed; "*": every other env
    overrides: dict  # Config fields for every cell (beyond the preset)
    report: dict  # jaxskills.report options for the analysis
    deviations: tuple
    # planning estimate of env steps/s summed over a cell's seeds, before the cell has run: one
    # number, or {env: number, "*": every other env}
    seed_steps_per_sec: float | dict
    compile_seconds: float
    report_seconds: float = 45.0  # the analysis per seed (three times this where it classifies)
    cells: tuple = ()  # the cells this budget trains (patterns as --only takes them); (): all
    cell_overrides: tuple = ()  # ((pattern, {Config field: value}), ...) beyond `overrides`
    # ((pattern, n), ...): at most n seeds for these cells, whatever --seeds says. The costly cells
    # of a budget whose matrix does not fit the machine time get fewer seeds, never fewer than 2,
    # rather than fewer env steps (a deviation the table states).
    cell_seeds: tuple = ()
    # the share of `seed_steps_per_sec` that a cell of one seed makes: on a GPU the vmapped seeds
    # fill the card, so one seed alone runs well below the sum over several; on a CPU they share it
    one_seed_share: float = 1.0
    # ((pattern, seed-steps/s), ...): a cell's speed measured outside the study (a benchmark of its
    # settings), which plans it before it has run, in place of the per-env speed and the rule for
    # more updates per env step
    cell_speeds: tuple = ()

    def planning_speed(self, env: str, seeds: int = 2) -> float:
        s = self.seed_steps_per_sec
        speed = float(s.get(env, s.get(BASE_ENV.get(env), s["*"])) if isinstance(s, dict) else s)
        return speed * (self.one_seed_share if seeds == 1 else 1.0)

    def planning_speed_text(self) -> str:
        s = self.seed_steps_per_sec
        one = "" if self.one_seed_share == 1.0 else f" ({self.one_seed_share:g}x for a cell of one seed)"
        if not isinstance(s, dict):
            return f"{s:,.0f} seed-steps/s{one}"
        envs = ", ".join(f"{e} {v:,.0f}" for e, v in s.items() if e != "*")
        return f"{envs} and elsewhere {s['*']:,.0f} seed-steps/s{one}"

    def cell_speed(self, cell_id: str) -> float | None:
        for pat, v in self.cell_speeds:
            if cell_id in select(pat):
                return float(v)
        return None

    def seeds_for(self, cell_id: str, seeds: int) -> int:
        for pat, n in self.cell_seeds:
            if cell_id in select(pat):
                return min(seeds, n)
        return seeds

    def total_steps(self, env: str) -> int:
        return int(self.steps.get(env, self.steps["*"]))


_PAPER_STEPS = {"inverted_pendulum": 1_000_000, "mountain_car": 1_000_000, "*": 10_000_000,
                MAZE: 1_000_000}
# the table's skills figure (the report's skills.png) shows the first 10 skills' rows; all 50 make
# a strip of 18-pixel rows once the export shrinks it to 900 px
_FIGURE_SKILLS = {"row_skills": 10, "grid_skills": 10}
# the CPU budgets' analysis: small frames, no GIFs, recoverability from random policies only
_CPU_REPORT = {**_FIGURE_SKILLS, "escape_skills": False, "gif_skills": 0, "frame_height": 120, "frame_width": 160}
_DEMO_AT_50 = ("`demo` preset at 50 skills: 32 envs, batch 256, 0.125 updates per env step, 2x256 nets "
               "(the paper: 1 env, batch 128, 1 update per env step, 2x300)")
_RANDOM_ONLY = ("recoverability from random policies only (the paper's judgement; `gpu` and `paper` also "
                "try every skill from each settled state)")
BUDGETS = {
    "paper": Budget(
        "paper", "paper", _PAPER_STEPS, {}, _FIGURE_SKILLS,
        ("the maze (no budget in the seed paper) trains 1M steps",
         "halfcheetah/diayn-utd1 is the same run as halfcheetah/diayn here (the paper already makes "
         "one update per env step) and is skipped"),
        seed_steps_per_sec=100.0, compile_seconds=60.0),
    "gpu": Budget(
        "gpu", "fast", _PAPER_STEPS, {}, {**_FIGURE_SKILLS, "gif_skills": 0},
        ("`fast` preset: 512 envs, batch 512, 0.125 updates per env step (the paper: 1 env, batch "
         "128, 1 update per env step), replay 1e6 (the paper: 1e7 on HalfCheetah)",
         "the maze (no budget in the seed paper) trains 1M steps",
         "2 seeds (not 3) on the 10M cells after halfcheetah/diayn but ant/diayn: 3 seeds of one "
         "take ~33 min of GPU, past the 30 device-minutes a working session gets, and a partial cell "
         "lives only on the warm machine; the proposal's and VIC's seed 2 train as cells of their own "
         "(halfcheetah/proposal-seed2, halfcheetah/vic-seed2), their records joined to the cell's; "
         "halfcheetah/diayn-utd1 (8x the updates: one seed fills a session) trains its seeds 0 and 1 "
         "as two such cells (halfcheetah/diayn-utd1, halfcheetah/diayn-utd1-seed1)"),
        # seed-steps/s measured in docs/study/gpu (env steps x seeds / train seconds, H200/H100):
        # halfcheetah/diayn 49.6k (3 seeds), hopper/diayn 72k (2); VALOR on the maze runs at a third
        # of DIAYN's speed there, so a 10M cell that has not run is planned a little below DIAYN's.
        # Ant's DIAYN step: 65.8k env steps/s for 2 seeds vmapped on an H200
        # (docs/results/h200-2026-12-25/ant_diayn.json); in the study ant/diayn made 84.6k (3
        # seeds) and ant/metra 64.8k (2), each in one call
        seed_steps_per_sec={"ant": 65_000.0, "*": 40_000.0}, compile_seconds=60.0,
        # one HalfCheetah DIAYN seed alone: 24.2k env steps/s on an H100
        # (docs/results/h100-2026-12-24/utd0.125.json), half the 3 seeds' 49.6k
        one_seed_share=0.5,
        # the control at 1 update per env step: one HalfCheetah seed alone makes 6.5k env steps/s
        # on an H100 (docs/results/h100-2026-12-24/utd1.0.json), 26 min for 10M, so each of its 2
        # seeds needs a session's device time of its own (seed 1: halfcheetah/diayn-utd1-seed1)
        cell_speeds=(("halfcheetah/diayn-utd1,halfcheetah/diayn-utd1-seed1", 6_500.0),),
        cell_seeds=(("hopper/diayn,halfcheetah/proposal,halfcheetah/vic,halfcheetah/valor,"
                     "halfcheetah/metra,halfcheetah/lsd,ant/metra,ant/lsd,ant_*/metra", 2),
                    ("halfcheetah/diayn-utd1", 1))),
    "cpu": Budget(
        "cpu", "demo",
        {"inverted_pendulum": 200_000, "mountain_car": 200_000, MAZE: 100_000, "*": 100_000},
        {"num_skills": 50, "buffer_size": 200_000},
        _CPU_REPORT,
        (_DEMO_AT_50,
         "env steps cut to 2-10 % of the paper's (100k locomotion, 200k InvertedPendulum / "
         "MountainCar), so claims of failure stay inconclusive",
         _RANDOM_ONLY, "replay 2e5 rows"),
        seed_steps_per_sec=800.0, compile_seconds=60.0,  # 3 seeds: 885 (HalfCheetah), 1071 (maze) measured
        # not the Ant variants: their question (why METRA's skills end their episodes) needs METRA
        # past where it learns, and at 100k env steps its reward is still ~0 (cells/ant__metra)
        cells=tuple(cid for cid, env, _, _ in MATRIX if env not in ANT_VARIANTS)),
    # The claims that fit a 2-core CPU at the paper's own totals (1M: InvertedPendulum, MountainCar,
    # the maze), and HalfCheetah DIAYN / proposal at the peer sizes for 2M of the paper's 10M (a
    # failure seen there is "holds at 2M of 10M", never "reproduced": claims.py).
    "cpu-full": Budget(
        "cpu-full", "demo",
        {"inverted_pendulum": 1_000_000, "mountain_car": 1_000_000, MAZE: 1_000_000,
         "halfcheetah": 2_000_000, "*": 10_000_000},
        {"num_skills": 50, "buffer_size": 1_000_000},
        _CPU_REPORT,
        (_DEMO_AT_50 + "; replay 1e6 as the paper's",
         "only the cells that fit a 2-core CPU: InvertedPendulum, MountainCar and the maze at the "
         "paper's 1M env steps; HalfCheetah DIAYN and proposal at 2M of the paper's 10M; beyond the "
         "paper, METRA and LSD on the maze at 1M",
         "HalfCheetah at the peer sizes: 256 envs, batch 256, 0.25 updates per env step, 2x256",
         _RANDOM_ONLY),
        # HalfCheetah at the peer sizes: 565 measured (3 seeds, 2 cores, niced); the 1M cells
        # 511-1,858 (VALOR and the pendulum / MountainCar slowest; each cell's run_info.json)
        seed_steps_per_sec={"halfcheetah": 565.0, "*": 800.0}, compile_seconds=60.0,
        cells=(f"{MAZE}/diayn", "mountain_car/diayn", "inverted_pendulum/diayn", f"{MAZE}/vic",
               f"{MAZE}/valor", "halfcheetah/diayn", "halfcheetah/proposal", f"{MAZE}/metra", f"{MAZE}/lsd"),
        cell_overrides=(("halfcheetah/*", {"num_envs": 256, "batch_size": 256, "utd": 0.25,
                                           "hidden": (256, 256)}),)),
    "smoke": Budget(
        "smoke", "demo", {"*": 160},
        {"num_skills": 4, "num_envs": 4, "batch_size": 32, "buffer_size": 1000, "min_replay": 40,
         "log_every": 80, "hidden": (16, 16), "disc_hidden": (16, 16), "episode_length": 40,
         "option_length": 10, "traj_points": 4},
        {"no_frames": False, "gif_skills": 0, "grid_skills": 4, "row_skills": 4, "frame_height": 48,
         "frame_width": 64, "untrained_episodes": 2, "untrained_steps": 5, "escape_steps": 5,
         "escape_random": 1, "escape_skills": False},
        ("a check of the study's machinery (the tests use it), no claim decided: the pure-JAX cells "
         "only (the maze's, MountainCar), 4 skills, 4 envs, 40-step episodes, 160 env steps; a "
         "Brax cell's compiles alone take minutes on a 2-core CPU",),
        seed_steps_per_sec=200.0, compile_seconds=60.0, report_seconds=25.0,
        cells=(f"{MAZE}/*", "mountain_car/diayn")),
}
NO_ESCAPE = {"escape_skills": False, "escape_random": 0}


@dataclasses.dataclass
class Cell:
    id: str
    env: str
    algo: str
    overrides: dict
    run_dir: str
    skip_reason: str = ""
    extends: str = ""  # a seed part's cell (SEED_PARTS): its records join that cell's

    @property
    def slug(self):
        return self.id.replace("/", "__")


class StudyError(ValueError):
    """Bad arguments: one line, exit code 2, before anything compiles."""


# --- planning ----------------------------------------------------------------------------------
def select(patterns, matrix=MATRIX):
    """Cell ids matching any of the comma-separated patterns ('hopper', 'halfcheetah/vic',
    'maze*', '*/diayn'); None selects all. An unmatched pattern is an error."""
    ids = [c[0] for c in matrix]
    if not patterns:
        return ids
    out = []
    for p in [p.strip() for p in patterns.split(",") if p.strip()]:
        hit = [i for i in ids if fnmatch.fnmatch(i, p) or fnmatch.fnmatch(i, p + "/*")
               or fnmatch.fnmatch(i.split("/")[1], p)]
        if not hit:
            raise StudyError(f"--only: '{p}' matches no cell; cells: {', '.join(ids)}")
        out += [i for i in hit if i not in out]
    return [i for i in ids if i in out]


def parse_sets(items):
    """--set [PATTERN:]FIELD=VALUE -> [(pattern or None, field, value)] (value parsed as JSON,
    else a string; '256,256' is a tuple)."""
    from jaxskills.train.config import Config

    names = {f.name for f in dataclasses.fields(Config)}
    out = []
    for s in items or ():
        pat, _, kv = s.rpartition(":") if ":" in s.split("=")[0] else ("", "", s)
        if "=" not in kv:
            raise StudyError(f"--set {s}: expected [PATTERN:]FIELD=VALUE, e.g. --set lr=1e-3")
        k, v = kv.split("=", 1)
        k = k.strip().replace("-", "_")
        if k not in names:
            raise StudyError(f"--set {s}: '{k}' is not a Config field (see python -m experiments.run --help)")
        try:
            val = json.loads(v)
        except json.JSONDecodeError:
            val = tuple(int(x) for x in v.split(",")) if v.replace(",", "").isdigit() and "," in v else v
        if isinstance(val, list):
            val = tuple(val)
        out.append((pat or None, k, val))
    return out


def seed_part(cid: str) -> tuple[str, int]:
    """The cell and the seed of the seed part `cid` (SEED_PARTS); ("", 0) for a cell of its own."""
    return _PARTS.get(cid, ("", 0))


def inactive_part(budget: Budget, seeds: int, cid: str) -> str:
    """Why the seed part `cid` (SEED_PARTS) trains nothing at this budget and --seeds, or "" where
    it trains: its cell trains that seed itself, or the study has fewer seeds."""
    base, n = seed_part(cid)
    if not base or budget.seeds_for(base, seeds) <= n < seeds:
        return ""
    return (f"{cid}: the {budget.name} budget at --seeds {seeds} trains "
            + (f"seed {n} in {base} itself" if n < seeds else f"no seed {n}"))


def make_cells(budget: Budget, out: str, seeds: int, only=None, sets=()):
    """The selected cells with their full Config, validated (one-line errors, nothing compiled)."""
    from jaxskills.train.config import make_config, validate

    chosen = select(only)
    in_budget = set(select(",".join(budget.cells))) if budget.cells else None
    cells, errs = [], []
    for cid, env, algo, ov in MATRIX:
        if cid not in chosen:
            continue
        base = seed_part(cid)[0]
        why = inactive_part(budget, seeds, cid)
        if why:
            if cid in (only or "").split(","):  # named, not matched by a pattern: say why it is not run
                errs.append(why)
            continue
        kw = dict(budget.overrides)
        for pat, cov in budget.cell_overrides:
            if cid in select(pat) or (base and base in select(pat)):
                kw.update(cov)
        kw.update({"seed": 0, "num_seeds": budget.seeds_for(cid, seeds), **ov, "algo": algo,
                   "total_steps": budget.total_steps(env)})  # the cell's own axis (and a part's seed) wins
        for pat, k, v in sets:
            if pat is None or cid in select(pat):
                kw[k] = v
        try:
            cfg = make_config(budget.preset, env, **kw)
            validate(cfg)
        except (ValueError, TypeError) as e:
            errs.append(f"{cid}: {str(e).splitlines()[0]}")
            continue
        skip = ("same run as halfcheetah/diayn at this budget (one update per env step already)"
                if cid.endswith("-utd1") and make_config(budget.preset, env, algo=algo).utd == 1.0 else "")
        if in_budget is not None and cid not in in_budget and base not in in_budget:
            skip = f"not in the {budget.name} budget"
        cells.append((Cell(cid, env, algo, kw, os.path.join(out, "runs", cid.replace("/", "__")), skip, base),
                      cfg))
    if errs:
        raise StudyError("; ".join(errs))
    return cells


def _measured_speed(cell_cfgs):
    """Seed-steps/s of the cells already trained in this study (their own timing), by cell id."""
    speed = {}
    for cell, cfg in cell_cfgs:
        secs = sum(s.get("train_seconds", 0.0) for s in sessions(cell.run_dir))
        steps = last_step(cell.run_dir)
        if secs > 0 and steps:
            speed[cell.id] = steps * cfg.num_seeds / secs
    return speed


def plan(budget, cell_cfgs, carried=None):
    """Rows (cell, env steps per seed, seeds, updates, estimated minutes, state) and the total.
    carried: {cell id: "analysed" | "trained"}, the state a --continue-from would give a cell."""
    speed = _measured_speed(cell_cfgs)
    carried = carried or {}
    rows, total = [], 0.0
    for cell, cfg in cell_cfgs:
        state = carried.get(cell.id) or cell_state(cell)
        done = cfg.total_steps if cell.id in carried else (last_step(cell.run_dir) or 0)
        bench = budget.cell_speed(cell.id)
        base = (speed.get(cell.id) or bench
                or budget.planning_speed(cell.env, cfg.num_seeds) / max(1.0, cfg.utd / 0.125 / 2))
        left = max(0, cfg.total_steps - done)
        est = 0.0 if cell.skip_reason else (left * cfg.num_seeds / base + (budget.compile_seconds if left else 0))
        if state not in ("analysed", "skipped"):  # HalfCheetah's 3 seeds: 125-143 s on the CPU
            est += cfg.num_seeds * budget.report_seconds * (3 if cell.env in CLASSIFY_ENVS else 1)
        total += est
        rows.append({"cell": cell.id, "env_steps": cfg.total_steps, "seeds": cfg.num_seeds,
                     "updates_per_env_step": cfg.utd, "done_steps": done, "est_minutes": est / 60,
                     "speed_from": "measured" if cell.id in speed else
                     "benchmark" if bench else "estimate", "state": state})
    return rows, total


# --- the cells' state on disk --------------------------------------------------------------------
def cell_state(cell) -> str:
    """'skipped', 'analysed', 'trained', 'failed', 'partial' (resumable) or 'new'."""
    if cell.skip_reason:
        return "skipped"
    done = sessions(cell.run_dir)
    finished = bool(done and done[-1].get("status") == "finished"
                    and os.path.exists(os.path.join(cell.run_dir, "eval.json")))
    if finished:
        a = read_json(analysis_path(cell))
        # an analysis where a seed's report failed is redone on the next run (after a fix); one cut
        # short between seeds goes on at its next seed
        done = (a and a.get("env_steps") == last_step(cell.run_dir) and not a.get("report_errors")
                and not a.get("pending"))
        return "analysed" if done else "trained"
    if os.path.exists(failed_path(cell)):
        return "failed"
    return "partial" if os.path.exists(os.path.join(cell.run_dir, "config.json")) else "new"


def failed_path(cell):
    return os.path.join(os.path.dirname(cell.run_dir), cell.slug + ".failed.json")


def analysis_path(cell):
    return os.path.join(os.path.dirname(os.path.dirname(cell.run_dir)), "analysis", cell.slug + ".json")


def write_json(path, obj):
    """Strict JSON (non-finite numbers as null), written atomically, its folder made."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    jsonio.write_json(path, obj)


# --- the study dir ---------------------------------------------------------------------------------
def spec_of(budget: Budget, seeds: int, sets) -> dict:
    """What OUT/study_spec.json holds: the settings that make a study (as JSON reads them back)."""
    return json.loads(json.dumps({"budget": budget.name, "seeds": seeds, "set": [list(s) for s in sets]}))


def check_out(out: str, spec: dict, planning: bool = False) -> None:
    """StudyError unless `out` may hold the study `spec`: a new or empty dir, or a study dir of
    the same settings (`planning`: a dir that is not one may be planned for, not written)."""
    path = os.path.join(out, "study_spec.json")
    old = read_json(path)
    if old is not None and old != spec:
        raise StudyError(f"--out {out} holds a study with {old}; this command asks for {spec}: "
                         f"use another --out or the same settings")
    if old is None and os.path.exists(path):
        raise StudyError(f"{path}: unreadable; nothing was changed: repair it (the settings the study "
                         f"was started with, e.g. {json.dumps(spec)}) or use another --out")
    if old is None and os.path.isdir(out) and os.listdir(out) and not planning:
        raise StudyError(f"--out {out} exists and is not a study dir (no study_spec.json)")
