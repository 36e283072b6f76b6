"""The seed paper's study in one command: train its matrix of runs, measure its claims, write a table.

    python -m experiments.study --budget cpu --out studies/cpu            # the whole matrix
    python -m experiments.study --budget gpu --out studies/gpu --plan     # what it would run, how long
    python -m experiments.study --budget gpu --out studies/gpu --only halfcheetah --max-minutes 9

Every cell of the matrix is an ordinary run dir (`OUT/runs/<env>__<algo>/`, trained by
`python -m experiments.run` in a child process and reported by `jaxskills.report`), with its
seeds vmapped in one program (`--num-seeds`). Rerunning the same command continues: finished cells
are skipped, interrupted ones resume exactly from their checkpoints, failed ones are retried.
`--max-minutes M` stops the running cell cleanly (SIGINT: it writes a checkpoint) after M minutes.
A cell that fails (non-finite values, a crash) is marked failed with its reason; the others run.

The claims, their metrics and thresholds are `jaxskills.analysis.claims`; docs/STUDY.md explains
them and holds the measured tables. Output: OUT/study.md (the table, the budget and every
deviation from the paper's settings), OUT/study.html (one self-contained page), OUT/study.json
(every number, per seed), OUT/img/ (the training-dynamics figures, the skills' frames).
"""
from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time

from jaxskills.jsonio import read_json as _read

# --- the matrix --------------------------------------------------------------------------------
# (cell id, env, algo, overrides of the budget's preset). "diayn-utd1" is the control for the
# budget: the budget's envs and batch but the paper's one update per env step.
DIAYN_ENVS = ("inverted_pendulum", "mountain_car", "hopper", "halfcheetah", "ant")
MAZE = "maze_square_bottleneck"
# Cheapest first, so that a study cut short has decided what it could.
MATRIX = ([(f"{MAZE}/{a}", MAZE, a, {"num_skills": 10}) for a in ("diayn", "vic", "valor")]  # EDL's 10
          + [(f"{e}/diayn", e, "diayn", {}) for e in DIAYN_ENVS[:4]]
          + [(f"halfcheetah/{a}", "halfcheetah", a, {}) for a in ("proposal", "vic")]
          + [("ant/diayn", "ant", "diayn", {}), ("halfcheetah/valor", "halfcheetah", "valor", {}),
             ("halfcheetah/diayn-utd1", "halfcheetah", "diayn", {"utd": 1.0})])
# cells whose claims need the recoverability classification (the escape tests of the report)
CLASSIFY_ENVS = ("halfcheetah", "ant")


@dataclasses.dataclass(frozen=True)
class Budget:
    """How long each cell trains and with which preset; `deviations` are written into the table."""
    name: str
    preset: str
    steps: dict  # env -> env steps per seed; "*": every other env
    overrides: dict  # Config fields for every cell (beyond the preset)
    report: dict  # jaxskills.report options for the analysis
    deviations: tuple
    seed_steps_per_sec: float  # planning estimate per (env, seed), before a cell has run
    compile_seconds: float
    report_seconds: float = 45.0  # the analysis per seed (three times this where it classifies)
    cells: tuple = ()  # the cells this budget trains (patterns as --only takes them); (): all
    cell_overrides: tuple = ()  # ((pattern, {Config field: value}), ...) beyond `overrides`

    def total_steps(self, env: str) -> int:
        return int(self.steps.get(env, self.steps["*"]))


_PAPER_STEPS = {"inverted_pendulum": 1_000_000, "mountain_car": 1_000_000, "*": 10_000_000,
                MAZE: 1_000_000}
BUDGETS = {
    "paper": Budget(
        "paper", "paper", _PAPER_STEPS, {}, {},
        ("the maze (no budget in the seed paper) trains 1M steps",
         "halfcheetah/diayn-utd1 is the same run as halfcheetah/diayn here (the paper already makes "
         "one update per env step) and is skipped"),
        seed_steps_per_sec=100.0, compile_seconds=60.0),
    "gpu": Budget(
        "gpu", "fast", _PAPER_STEPS, {}, {"gif_skills": 0},
        ("`fast` preset: 512 envs, batch 512, 0.125 updates per env step (the paper: 1 env, batch "
         "128, 1 update per env step), replay 1e6 (the paper: 1e7 on HalfCheetah)",
         "the maze (no budget in the seed paper) trains 1M steps"),
        # measured: halfcheetah/diayn, 3 seeds vmapped, 16.4k env steps/s per seed on an H200
        seed_steps_per_sec=16_000.0, compile_seconds=60.0),
    "cpu": Budget(
        "cpu", "demo",
        {"inverted_pendulum": 200_000, "mountain_car": 200_000, MAZE: 100_000, "*": 100_000},
        {"num_skills": 50, "buffer_size": 200_000},
        {"escape_skills": False, "gif_skills": 0, "grid_skills": 10, "row_skills": 10,
         "frame_height": 120, "frame_width": 160},
        ("`demo` preset at 50 skills: 32 envs, batch 256, 0.125 updates per env step, 2x256 nets "
         "(the paper: 1 env, batch 128, 1 update per env step, 2x300)",
         "env steps cut to 2-10 % of the paper's (100k locomotion, 200k InvertedPendulum / "
         "MountainCar), so claims of failure stay inconclusive",
         "recoverability from random policies only (the paper's judgement; `gpu` and `paper` also "
         "try every skill from each settled state)", "replay 2e5 rows"),
        seed_steps_per_sec=800.0, compile_seconds=60.0),  # 3 seeds: 885 (HalfCheetah), 1071 (maze) measured
    # The claims that fit a 2-core CPU at the paper's own totals (1M: InvertedPendulum, MountainCar,
    # the maze), and HalfCheetah DIAYN / proposal at the peer sizes for 2M of the paper's 10M (a
    # failure seen there is "holds at 2M of 10M", never "reproduced": claims.py).
    "cpu-full": Budget(
        "cpu-full", "demo",
        {"inverted_pendulum": 1_000_000, "mountain_car": 1_000_000, MAZE: 1_000_000,
         "halfcheetah": 2_000_000, "*": 10_000_000},
        {"num_skills": 50, "buffer_size": 1_000_000},
        {"escape_skills": False, "gif_skills": 0, "grid_skills": 10, "row_skills": 10,
         "frame_height": 120, "frame_width": 160},
        ("`demo` preset at 50 skills: 32 envs, batch 256, 0.125 updates per env step, 2x256 nets "
         "(the paper: 1 env, batch 128, 1 update per env step, 2x300); replay 1e6 as the paper's",
         "only the cells that fit a 2-core CPU: InvertedPendulum, MountainCar and the maze at the "
         "paper's 1M env steps; HalfCheetah DIAYN and proposal at 2M of the paper's 10M",
         "HalfCheetah at the peer sizes: 256 envs, batch 256, 0.25 updates per env step, 2x256",
         "recoverability from random policies only (the paper's judgement; `gpu` and `paper` also "
         "try every skill from each settled state)"),
        seed_steps_per_sec=800.0, compile_seconds=60.0,
        cells=(f"{MAZE}/diayn", "mountain_car/diayn", "inverted_pendulum/diayn", f"{MAZE}/vic",
               f"{MAZE}/valor", "halfcheetah/diayn", "halfcheetah/proposal"),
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
         "only (the maze's three, MountainCar), 4 skills, 4 envs, 40-step episodes, 160 env steps; a "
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


def make_cells(budget: Budget, out: str, seeds: int, only=None, sets=()):
    """The selected cells with their full Config, validated (one-line errors, nothing compiled)."""
    from jaxskills.train.config import make_config, validate

    chosen = select(only)
    in_budget = set(select(",".join(budget.cells))) if budget.cells else None
    cells, errs = [], []
    for cid, env, algo, ov in MATRIX:
        if cid not in chosen:
            continue
        kw = dict(budget.overrides)
        for pat, cov in budget.cell_overrides:
            if cid in select(pat):
                kw.update(cov)
        kw.update({**ov, "algo": algo, "seed": 0, "num_seeds": seeds,  # the cell's own axis wins
                   "total_steps": budget.total_steps(env)})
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
        if in_budget is not None and cid not in in_budget:
            skip = f"not in the {budget.name} budget"
        cells.append((Cell(cid, env, algo, kw, os.path.join(out, "runs", cid.replace("/", "__")), skip),
                      cfg))
    if errs:
        raise StudyError("; ".join(errs))
    return cells


def _measured_speed(cell_cfgs):
    """Seed-steps/s of the cells already trained in this study (their own timing), by env."""
    speed = {}
    for cell, cfg in cell_cfgs:
        info = _read(os.path.join(cell.run_dir, "run_info.json")) or {}
        secs = sum(s.get("train_seconds", 0.0) for s in info.get("sessions", []))
        steps = _last_step(cell.run_dir)
        if secs > 0 and steps:
            speed[cell.id] = steps * cfg.num_seeds / secs
    return speed


def plan(budget, cell_cfgs):
    """Rows (cell, env steps per seed, seeds, updates, estimated minutes, state) and the total."""
    speed = _measured_speed(cell_cfgs)
    rows, total = [], 0.0
    for cell, cfg in cell_cfgs:
        done = _last_step(cell.run_dir) or 0
        base = speed.get(cell.id) or budget.seed_steps_per_sec / max(1.0, cfg.utd / 0.125 / 2)
        left = max(0, cfg.total_steps - done)
        est = 0.0 if cell.skip_reason else (left * cfg.num_seeds / base + (budget.compile_seconds if left else 0))
        if cell_state(cell) not in ("analysed", "skipped"):  # HalfCheetah's 3 seeds: 125-143 s on the CPU
            est += cfg.num_seeds * budget.report_seconds * (3 if cell.env in CLASSIFY_ENVS else 1)
        total += est
        rows.append({"cell": cell.id, "env_steps": cfg.total_steps, "seeds": cfg.num_seeds,
                     "updates_per_env_step": cfg.utd, "done_steps": done, "est_minutes": est / 60,
                     "speed_from": "measured" if cell.id in speed else "estimate",
                     "state": cell_state(cell)})
    return rows, total


# --- the cells' state on disk --------------------------------------------------------------------
def _last_step(run_dir):
    path = os.path.join(run_dir, "metrics.jsonl")
    if not os.path.exists(path):
        return 0
    step = 0
    with open(path) as f:
        for line in f:
            try:
                step = max(step, int(json.loads(line)["env_steps"]))
            except (ValueError, KeyError, json.JSONDecodeError):
                pass
    return step


def cell_state(cell) -> str:
    """'skipped', 'analysed', 'trained', 'failed', 'partial' (resumable) or 'new'."""
    if cell.skip_reason:
        return "skipped"
    info = _read(os.path.join(cell.run_dir, "run_info.json"))
    finished = bool(info and info.get("sessions") and info["sessions"][-1].get("status") == "finished"
                    and os.path.exists(os.path.join(cell.run_dir, "eval.json")))
    if finished:
        a = _read(_analysis_path(cell))
        # an analysis where a seed's report failed is redone on the next run (after a fix)
        done = a and a.get("env_steps") == _last_step(cell.run_dir) and not a.get("report_errors")
        return "analysed" if done else "trained"
    if os.path.exists(_failed_path(cell)):
        return "failed"
    return "partial" if os.path.exists(os.path.join(cell.run_dir, "config.json")) else "new"


def _failed_path(cell):
    return os.path.join(os.path.dirname(cell.run_dir), cell.slug + ".failed.json")


def _analysis_path(cell):
    return os.path.join(os.path.dirname(os.path.dirname(cell.run_dir)), "analysis", cell.slug + ".json")


def write_json(path, obj):
    """Strict JSON (non-finite numbers as null), written atomically."""
    from jaxskills import jsonio

    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    jsonio.write_json(path, obj)


# --- training one cell -----------------------------------------------------------------------------
def _flags(kw, env):
    out = ["--env", env]
    for k, v in kw.items():
        flag = "--" + k.replace("_", "-")
        if isinstance(v, bool):
            out.append(flag if v else "--no-" + k.replace("_", "-"))
        elif isinstance(v, tuple):
            out += [flag, ",".join(map(str, v))]
        else:
            out += [flag, str(v)]
    return out


def train_command(cell, budget):
    if os.path.exists(os.path.join(cell.run_dir, "config.json")):
        return [sys.executable, "-m", "experiments.run", "--resume", cell.run_dir,
                "--total-steps", str(cell.overrides["total_steps"])]
    return ([sys.executable, "-m", "experiments.run", "--preset", budget.preset]
            + _flags(cell.overrides, cell.env) + ["--run-dir", cell.run_dir])


def _fmt_s(s):
    s = max(0, int(s))
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def run_cell(cell, cfg, budget, deadline, log, quiet=False):
    """Train (or resume) one cell in a child process; 'done', 'stopped' (deadline) or 'failed'."""
    cmd = train_command(cell, budget)
    os.makedirs(os.path.dirname(cell.run_dir), exist_ok=True)
    logf = os.path.join(os.path.dirname(cell.run_dir), cell.slug + ".log")
    if os.path.exists(_failed_path(cell)):
        os.remove(_failed_path(cell))
    t0, stopped = time.time(), False
    with open(logf, "a") as lf:
        lf.write(f"\n$ {' '.join(cmd)}\n")
        lf.flush()
        child = subprocess.Popen(cmd + ["--quiet"], stdout=lf, stderr=subprocess.STDOUT,
                                 start_new_session=True)
        try:
            while child.poll() is None:
                time.sleep(1.0)
                _poll(child, cell, cfg, deadline, stopped, log, quiet, t0)
                stopped = stopped or bool(deadline and time.time() > deadline)
        except KeyboardInterrupt:  # Ctrl-C: let the run write its checkpoint, then stop the study
            os.killpg(child.pid, signal.SIGINT)
            child.wait()
            raise
    if not quiet:
        print(file=sys.stderr)
    rc = child.returncode
    if rc == 0:
        return "done"
    if stopped and rc in (130, 0):
        return "stopped"
    with open(logf) as f:
        lines = [ln.strip() for ln in f if ln.strip()]
    errs = [ln for ln in lines if ln.startswith("error:")]
    said = [ln for ln in lines if not ln.startswith("$ ")]  # the child's own output
    reason = errs[-1] if errs else (said[-1] if said else "no output")
    if rc < 0:
        reason = f"killed by {signal.Signals(-rc).name}" + (f" after: {said[-1]}" if said else "")
    reason = reason[:300]
    write_json(_failed_path(cell), {"exit_code": rc, "reason": reason, "log": os.path.basename(logf)})
    log(f"  {cell.id} failed (exit {rc}): {reason}")
    return "failed"


def _poll(child, cell, cfg, deadline, stopped, log, quiet, t0):
    """One look at a training child: stop it at the deadline, show its progress."""
    if deadline and time.time() > deadline and not stopped:
        log(f"  --max-minutes reached: stopping {cell.id} at its next checkpoint")
        os.killpg(child.pid, signal.SIGINT)
    if not quiet:
        step = _last_step(cell.run_dir)
        sps = step and _last_row(cell.run_dir).get("steps_per_sec", 0)
        eta = (cfg.total_steps - step) / sps if sps else float("nan")
        left = ("evaluating" if step >= cfg.total_steps else "compiling or resuming" if not sps
                else f"ETA {_fmt_s(eta)}" if math.isfinite(eta) else "")
        msg = (f"  {cell.id}: {step:,}/{cfg.total_steps:,} env steps, {sps or 0:,.0f} steps/s, {left} "
               f"({_fmt_s(time.time() - t0)})")
        print(f"\r{msg:<100}", end="", file=sys.stderr, flush=True)


def _last_row(run_dir):
    path = os.path.join(run_dir, "metrics.jsonl")
    try:
        with open(path) as f:
            lines = [ln for ln in f if ln.strip()]
        return json.loads(lines[-1]) if lines else {}
    except (OSError, json.JSONDecodeError):
        return {}


# --- analysing one cell ----------------------------------------------------------------------------
def analyse_cell(cell, cfg, budget, img_dir, log, between=lambda: None):
    """Report every seed of a finished cell (seed 0 last, with frames: its report.html stays) and
    keep per seed what the claims read. `between()` runs after each seed (`_SigintDeferred.check`:
    a Ctrl-C stops the analysis there)."""
    from jaxskills.analysis import claims
    from jaxskills.analysis.report import make_report, read_metrics

    ev = _read(os.path.join(cell.run_dir, "eval.json"))
    rows = read_metrics(cell.run_dir)
    step = _last_step(cell.run_dir)
    per_seed = ev.get("per_seed") or [ev]
    opts = dict(budget.report)
    if cell.env not in CLASSIFY_ENVS:
        opts.update(NO_ESCAPE)
    recs, errors = [None] * len(per_seed), {}
    log(f"  analysing {cell.id}: {len(per_seed)} seed(s)")
    for i in reversed(range(len(per_seed))):
        t = time.time()
        o = {**opts, "quiet": True, "seed_index": i}
        if i:
            o["no_frames"] = True
        try:
            summary = make_report(cell.run_dir, **o)
        except Exception as e:  # noqa: BLE001 - the table still gets eval.json's numbers
            errors[str(i)] = f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"
            log(f"  {cell.id} seed {i}: report failed ({errors[str(i)]}); the next run redoes it")
            summary = None
        recs[i] = claims.seed_record(summary, per_seed[i], rows, i, cfg.episode_length, step)
        log(f"  analysed {cell.id} seed {i} in {time.time() - t:.0f}s")
        between()
    frames = os.path.join(cell.run_dir, "report", "skills.png")
    if os.path.exists(frames):
        os.makedirs(img_dir, exist_ok=True)
        shutil.copyfile(frames, os.path.join(img_dir, f"skills_{cell.slug}.png"))
    result = {"cell": cell.id, "env_steps": step, "seeds": list(range(len(per_seed))), "records": recs,
              "report_errors": errors}
    write_json(_analysis_path(cell), result)
    return result


class _SigintDeferred:
    """While the study itself computes (the analysis: JAX, MuJoCo's offscreen renderer and
    matplotlib in this process), SIGINT only sets a flag, and `check()` raises KeyboardInterrupt at
    a point in Python between seeds: an exception unwound through that C code, and the interpreter's
    teardown behind it with its threads mid-call, can end in a segfault (exit 139) instead of 130.
    A second SIGINT exits at once with 130 (the cell's analysis is redone by the next run)."""

    def __init__(self, log):
        self.log, self.hit, self.prev = log, False, None

    def _handler(self, signum, frame):
        if self.hit:
            self.log("interrupted again: stopping now; the cell's analysis is redone by the next run")
            _flush_and_exit(130)
        self.hit = True
        self.log("  SIGINT: stopping after this seed's analysis (SIGINT again: at once)")

    def check(self):
        if self.hit:
            raise KeyboardInterrupt

    def __enter__(self):
        self.prev = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self.prev)
        if exc[0] is None:
            self.check()


def _flush_and_exit(code):
    """Exit now without the interpreter's teardown (XLA's and the renderer's threads may be mid-call)."""
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


# --- the training-dynamics figure -----------------------------------------------------------------
DYNAMICS = (("log q (discriminator)", ("log_q_mean", "fresh_log_q")), ("discriminator accuracy", ("disc_acc",)),
            ("policy entropy", ("entropy",)), ("env return per episode", ("ep_return",)),
            ("x speed of the options, mean |v|", ("x_speed",)))


def dynamics_figure(env, cells, path):
    """Mean and band (min-max over seeds) of each training metric against env steps, one line per
    cell of `env`: the DIAYN paper's Fig. 2(c) for every env of the study."""
    from jaxskills.analysis.plots import band_figure
    from jaxskills.analysis.report import read_metrics

    series = {c.id.split("/", 1)[1]: read_metrics(c.run_dir) for c in cells}
    return band_figure(series, DYNAMICS, path, f"{env}: training dynamics (mean, band = min-max over seeds)")


# --- the table ---------------------------------------------------------------------------------------
PAPER_FIGURE = {  # what the paper shows beside each env (Fig. 1 and the supplementary figure)
    "halfcheetah": "Fig. 1 (left): HalfCheetah options, one row each, frames of a deterministic episode; "
                   "bottom right: the discriminator's loss. Supplementary Fig.: 20 of 50 options, each "
                   "holding a fixed pose for the whole episode.",
    "hopper": "Fig. 1 (top right): Hopper options striding forward and tip-toeing in place.",
}


def build_tables(budget, cell_cfgs, out, seeds, commit):
    from jaxskills.analysis import claims
    from jaxskills.train.rundir import report_staleness

    by_cell, cells_out = {}, []
    for cell, cfg in cell_cfgs:
        a = _read(_analysis_path(cell))
        state = cell_state(cell)
        failed = _read(_failed_path(cell)) if state == "failed" else None
        if a and state == "analysed":
            by_cell[cell.id] = a["records"]
        cells_out.append({"cell": cell.id, "state": state, "run_dir": os.path.relpath(cell.run_dir, out),
                          "env_steps": _last_step(cell.run_dir), "total_steps": cfg.total_steps,
                          "seeds": cfg.num_seeds, "reason": (failed or {}).get("reason") or cell.skip_reason,
                          "report": os.path.relpath(os.path.join(cell.run_dir, "report.html"), out)
                          if os.path.exists(os.path.join(cell.run_dir, "report.html")) else None,
                          "report_stale": report_staleness(cell.run_dir),  # None: of the newest checkpoint
                          "commits": sorted({(x.get("git_commit") or "?")[:7] for x in
                                             (_read(os.path.join(cell.run_dir, "run_info.json")) or {})
                                             .get("sessions", [])})})
    rows = claims.evaluate_claims(by_cell)
    trained_on = sorted({(s.get("git_commit") or "?")[:7] for c, _ in cell_cfgs
                         for s in (_read(os.path.join(c.run_dir, "run_info.json")) or {}).get("sessions", [])})
    spec = _read(os.path.join(out, "study_spec.json")) or {}
    sets = "".join(f" --set {p + ':' if p else ''}{k}={v}" for p, k, v in spec.get("set", []))
    return {"budget": dataclasses.asdict(budget), "seeds": seeds, "commit": commit, "trained_on": trained_on,
            "command": f"python -m experiments.study --budget {budget.name} --seeds {seeds} --out {out}{sets}",
            "cells": cells_out, "claims": rows, "per_cell": by_cell,
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _md_escape(s):
    return str(s).replace("|", "\\|")


def write_markdown(study, path):
    b = study["budget"]
    lines = [f"# Study: budget `{b['name']}`", "",
             f"Command: `{study['command']}`; cells trained on commit(s) "
             f"{', '.join(f'`{c}`' for c in study['trained_on']) or 'none yet'}, table written on `{study['commit']}`"
             + (f", claims judged on `{study['judged_on']}`" if study.get("judged_on") else "") + "; "
             f"{study['seeds']} seed(s) per cell; written {study['written']}.", "",
             "| # | section | claim | metric | threshold | measured (mean [min, max] over seeds) | verdict |",
             "|---|---|---|---|---|---|---|"]
    for r in study["claims"]:
        lines.append("| " + " | ".join(_md_escape(x) for x in (r["claim"], r["section"], r["text"], r["metric"],
                                                                r["threshold"], r["measured"],
                                                                f"**{r['verdict']}**")) + " |")
    lines += ["", "## Budget and deviations from the paper's settings", "",
              f"Preset `{b['preset']}`; env steps per seed: "
              + ", ".join(f"{k} {v:,}" for k, v in b["steps"].items()) + "; overrides: "
              + (", ".join(f"{k}={v}" for k, v in b["overrides"].items()) or "none") + ".", ""]
    lines += [f"- {d}" for d in b["deviations"]]
    lines += ["", "## Cells", "", "| cell | state | env steps | seeds | trained on | report | note |",
              "|---|---|---|---|---|---|---|"]
    for c in study["cells"]:
        rep = (f"[report]({c['report']})" + (" (stale)" if c.get("report_stale") else "")) if c["report"] else ""
        commits = ", ".join(f"`{x}`" for x in c.get("commits", []))
        lines.append(f"| {c['cell']} | {c['state']} | {c['env_steps']:,} / {c['total_steps']:,} | {c['seeds']} | "
                     f"{commits} | {rep} | {_md_escape(c['reason'] or '')} |")
    figs = study.get("figures", {})
    if figs:
        lines += ["", "## Training dynamics and skills", ""]
        for env, fs in figs.items():
            for name in fs:
                lines.append(f"![{env}]({name})")
    with open(path + ".tmp", "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(path + ".tmp", path)


def write_html(study, out):
    from jaxskills.analysis import html

    verdicts = [[r["claim"], r["section"], r["text"], r["measured"], r["threshold"], r["verdict"]]
                for r in study["claims"]]
    b = study["budget"]
    sections = [{"title": "Claims", "text": f"Budget {b['name']} (preset {b['preset']}), {study['seeds']} "
                 f"seed(s) per cell, commit {study['commit']}. Command: {study['command']}",
                 "table": [["#", "section", "claim", "measured", "threshold", "verdict"]] + verdicts},
                {"title": "Deviations from the paper's settings", "text": "\n\n".join(b["deviations"])},
                {"title": "Cells", "table": [["cell", "state", "env steps", "seeds", "note"]]
                 + [[c["cell"], c["state"], f"{c['env_steps']:,} / {c['total_steps']:,}", c["seeds"],
                     c["reason"] or ""] for c in study["cells"]]}]
    for env, fs in study.get("figures", {}).items():
        imgs = [(os.path.basename(f), os.path.join(out, f)) for f in fs]
        claim_txt = [f"claim {r['claim']}: {r['verdict']} ({r['measured']})" for r in study["claims"]
                     if any(c.startswith(env + "/") for c in r["cells"])]
        sections.append({"title": env, "text": "\n\n".join(
            ([f"The paper: {PAPER_FIGURE[env]}"] if env in PAPER_FIGURE else []) + claim_txt), "images": imgs})
    return html.write_report(out, sections, title=f"jaxskills study ({b['name']} budget)", filename="study.html")


def write_outputs(budget, cell_cfgs, out, seeds):
    from jaxskills.train import loop

    study = build_tables(budget, cell_cfgs, out, seeds, loop._git("rev-parse", "--short", "HEAD"))
    img = os.path.join(out, "img")
    os.makedirs(img, exist_ok=True)
    figures = {}
    for env in dict.fromkeys(c.env for c, _ in cell_cfgs):
        cells = [c for c, _ in cell_cfgs if c.env == env and os.path.exists(os.path.join(c.run_dir, "metrics.jsonl"))]
        fs = []
        if cells:
            p = dynamics_figure(env, cells, os.path.join(img, f"dynamics_{env}.png"))
            if p:
                fs.append(os.path.relpath(p, out))
        for c in cells:
            f = os.path.join(img, f"skills_{c.slug}.png")
            if os.path.exists(f) and c.algo == "diayn" and not c.id.endswith("-utd1"):
                fs.append(os.path.relpath(f, out))
        if fs:
            figures[env] = fs
    study["figures"] = figures
    write_json(os.path.join(out, "study.json"), study)
    write_markdown(study, os.path.join(out, "study.md"))
    write_html(study, out)
    return study


# --- command line --------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"error: {message} (see --help)\n")


def build_parser():
    p = _Parser(description="Rerun the seed paper's study: train the matrix, measure every claim, write "
                            "study.md / study.html / study.json (docs/STUDY.md).",
                formatter_class=argparse.ArgumentDefaultsHelpFormatter, allow_abbrev=False)
    p.add_argument("--budget", choices=list(BUDGETS),
                   help="paper: the paper's settings and totals; gpu: the fast preset at the paper's "
                        "totals; cpu: a short matrix on a 2-core CPU; cpu-full: the cells that fit a CPU at the paper's totals; smoke: the tests' tiny cells")
    p.add_argument("--out", help="study dir (rerun the same command to continue it)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per cell, vmapped in one program")
    p.add_argument("--only", default=None, help="comma-separated cells to run, e.g. hopper or "
                                                "halfcheetah/vic or 'maze*' (the table shows every cell)")
    p.add_argument("--plan", action="store_true", help="print the cells, env steps and a time estimate; run nothing")
    p.add_argument("--max-minutes", type=float, default=0.0,
                   help="stop cleanly (at a checkpoint) after this many minutes; 0: no limit")
    p.add_argument("--set", action="append", default=[], metavar="[PATTERN:]FIELD=VALUE",
                   help="override a Config field for every cell (or the cells matching PATTERN)")
    p.add_argument("--no-analysis", action="store_true", help="train only; the table is written next time")
    p.add_argument("--export", metavar="DIR", default=None,
                   help="copy the table (study.md, study.json) and its figures, shrunk to small PNGs, to DIR "
                        "(e.g. docs/study/cpu); trains nothing")
    p.add_argument("--continue-from", metavar="DIR", default=None,
                   help="start from the analysed cells of an --export (e.g. docs/study/gpu, committed from "
                        "another machine): they are copied into --out where it lacks them, the rest is trained")
    p.add_argument("--rejudge", metavar="DIR", default=None,
                   help="judge the claims of the table in DIR (a study dir or an export, e.g. docs/study/cpu) "
                        "again from its per-seed records under the current claims.py; trains nothing")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def _run_all(run_cells, budget, deadline, args, log, all_cells=()) -> bool:
    """Train and analyse each cell not yet analysed, rewriting the table after each; True if the
    deadline stopped it."""
    late = lambda: bool(deadline) and time.time() > deadline  # noqa: E731
    for n, (cell, cfg) in enumerate(run_cells, 1):
        state = cell_state(cell)
        if state in ("skipped", "analysed"):
            continue
        if late():
            return True
        if state != "trained":
            log(f"[{n}/{len(run_cells)}] {cell.id}: {cfg.num_seeds} seed(s) x {cfg.total_steps:,} env steps "
                f"({'resuming' if state in ('partial', 'failed') else 'new'})")
            res = run_cell(cell, cfg, budget, deadline, log, args.quiet)
            if res == "stopped":
                return True
            if res == "failed":
                continue
        if not args.no_analysis and not late():
            with _SigintDeferred(log) as sigint:
                analyse_cell(cell, cfg, budget, os.path.join(args.out, "img"), log, sigint.check)
                write_outputs(budget, all_cells, args.out, args.seeds)  # a study cut short has its table
    return late()


CELL_FILES = ("config.json", "run_info.json", "eval.json", "summary.json", "metrics.jsonl")


def export(out: str, dest: str, max_px: int = 900) -> list:
    """study.md, study.json, study_spec.json and img/*.png of the study in `out` into `dest`
    (figures shrunk to at most `max_px` on a side), for committing next to the docs, and of each
    analysed cell its small files (`CELL_FILES` in cells/SLUG/, its analysis in analysis/SLUG.json:
    no checkpoints) so that `--continue-from dest` carries the finished cells to a study on
    another machine. Returns the files written."""
    from PIL import Image

    if not os.path.exists(os.path.join(out, "study.json")):
        raise StudyError(f"--export: {out} has no study.json yet (run the study first)")
    os.makedirs(os.path.join(dest, "img"), exist_ok=True)
    written = []
    for name in ("study.md", "study.json", "study_spec.json"):
        shutil.copyfile(os.path.join(out, name), os.path.join(dest, name))
        written.append(os.path.join(dest, name))
    for c in _read(os.path.join(out, "study.json")).get("cells", []):
        if c["state"] != "analysed":
            continue
        slug = os.path.basename(c["run_dir"])
        os.makedirs(os.path.join(dest, "cells", slug), exist_ok=True)
        os.makedirs(os.path.join(dest, "analysis"), exist_ok=True)
        pairs = [(os.path.join(out, c["run_dir"], n), os.path.join(dest, "cells", slug, n)) for n in CELL_FILES]
        pairs.append((os.path.join(out, "analysis", slug + ".json"), os.path.join(dest, "analysis", slug + ".json")))
        for src, dst in pairs:
            if os.path.exists(src):
                shutil.copyfile(src, dst)
                written.append(dst)
    # the cells' reports stay in the study dir: name them there rather than link where they are not
    _unlink_reports(os.path.join(dest, "study.md"))
    for name in sorted(os.listdir(os.path.join(out, "img"))):
        if name.endswith(".png"):
            im = Image.open(os.path.join(out, "img", name))
            im.thumbnail((max_px, max_px))
            im.save(os.path.join(dest, "img", name), optimize=True)
            written.append(os.path.join(dest, "img", name))
    return written


def continue_from(src: str, out: str, spec: dict, cells) -> list:
    """The analysed cells of an export (`--export`'s cells/ and analysis/) put into the study dir
    `out` where it has no run dir of theirs yet, with their skills figure: the study then counts
    them as analysed and trains the rest. The export's settings must be this study's. Returns
    the cell ids carried."""
    theirs = _read(os.path.join(src, "study_spec.json"))
    if theirs is None:
        raise StudyError(f"--continue-from {src}: no study_spec.json there (not an --export of a study)")
    if theirs != spec:
        raise StudyError(f"--continue-from {src} holds a study with {theirs}; this command asks for {spec}")
    carried = []
    for cell in cells:
        have = os.path.join(src, "cells", cell.slug)
        if not os.path.isdir(have) or os.path.exists(cell.run_dir):
            continue
        os.makedirs(cell.run_dir)
        for n in CELL_FILES:
            if os.path.exists(os.path.join(have, n)):
                shutil.copyfile(os.path.join(have, n), os.path.join(cell.run_dir, n))
        os.makedirs(os.path.dirname(_analysis_path(cell)), exist_ok=True)
        shutil.copyfile(os.path.join(src, "analysis", cell.slug + ".json"), _analysis_path(cell))
        fig = os.path.join(src, "img", f"skills_{cell.slug}.png")
        if os.path.exists(fig):
            os.makedirs(os.path.join(out, "img"), exist_ok=True)
            shutil.copyfile(fig, os.path.join(out, "img", os.path.basename(fig)))
        carried.append(cell.id)
    return carried


def rejudge(dest: str) -> dict:
    """The claims of a written (or exported) table judged again from its per-seed records
    (study.json's per_cell) under the current `claims.py`: study.json and study.md rewritten in
    place, nothing trained or analysed."""
    from jaxskills.analysis import claims
    from jaxskills.train import loop

    study = _read(os.path.join(dest, "study.json"))
    if not study or "per_cell" not in study:
        raise StudyError(f"--rejudge: {dest} has no study.json with per-seed records")
    study["claims"] = claims.evaluate_claims(study["per_cell"])
    study["judged_on"] = loop._git("rev-parse", "--short", "HEAD")
    write_json(os.path.join(dest, "study.json"), study)
    write_markdown(study, os.path.join(dest, "study.md"))
    if not os.path.exists(os.path.join(dest, "study_spec.json")):  # an export: its reports stay behind
        _unlink_reports(os.path.join(dest, "study.md"))
    return study


def _unlink_reports(md):
    with open(md) as f:
        text = re.sub(r"\[report\]\((runs/[^)]+)\)", r"`\1` (study dir)", f.read())
    with open(md, "w") as f:
        f.write(text)


def _spec(budget, seeds, sets):
    return {"budget": budget.name, "seeds": seeds, "set": [list(s) for s in sets]}


def main(argv=None) -> int:
    from jaxskills import cli_setup; cli_setup()  # XLA GPU defaults, quiet third-party start-up: before JAX starts
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.rejudge and not (args.budget and args.out):
        parser.error("the following arguments are required: --budget, --out")
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    if args.rejudge:
        try:
            study = rejudge(args.rejudge)
        except StudyError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        log(f"judged {len(study['claims'])} claims again in {args.rejudge}: "
            + ", ".join(f"{r['claim']} {r['verdict']}" for r in study["claims"]))
        return 0
    try:
        if args.seeds < 1:
            raise StudyError(f"--seeds must be >= 1, got {args.seeds}")
        if args.max_minutes < 0:
            raise StudyError(f"--max-minutes must be >= 0, got {args.max_minutes}")
        budget = BUDGETS[args.budget]
        sets = parse_sets(args.set)
        spec_path = os.path.join(args.out, "study_spec.json")
        old = _read(spec_path)
        new = json.loads(json.dumps(_spec(budget, args.seeds, sets)))
        if old is not None and old != new:
            raise StudyError(f"--out {args.out} holds a study with {old}; this command asks for {new}: "
                             f"use another --out or the same settings")
        if old is None and os.path.exists(spec_path):
            raise StudyError(f"{spec_path}: unreadable; nothing was changed: repair it (the settings the study "
                             f"was started with, e.g. {json.dumps(new)}) or use another --out")
        if old is None and os.path.isdir(args.out) and os.listdir(args.out) and not args.plan:
            raise StudyError(f"--out {args.out} exists and is not a study dir (no study_spec.json)")
        all_cells = make_cells(budget, args.out, args.seeds, None, sets)
        chosen = set(select(args.only))
    except StudyError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.export:
        try:
            files = export(args.out, args.export)
        except StudyError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        log(f"exported {len(files)} files to {args.export}")
        return 0
    run_cells = [(c, cfg) for c, cfg in all_cells if c.id in chosen]
    rows, total = plan(budget, run_cells)
    if args.plan:
        print(f"budget {budget.name} (preset {budget.preset}), {args.seeds} seed(s) per cell, out {args.out}")
        print(f"{'cell':32s} {'env steps':>12s} {'seeds':>5s} {'utd':>6s} {'done':>12s} {'est. min':>9s}  state")
        for r in rows:
            print(f"{r['cell']:32s} {r['env_steps']:>12,} {r['seeds']:>5d} {r['updates_per_env_step']:>6g} "
                  f"{r['done_steps']:>12,} {r['est_minutes']:>9.1f}  {r['state']} ({r['speed_from']})")
        print(f"total: about {total / 60:.0f} minutes (a cell's own speed where it has run, else "
              f"{budget.seed_steps_per_sec:,.0f} seed-steps/s, halved per doubling of updates per env "
              f"step past 0.25, {budget.compile_seconds:.0f} s compile per cell and {budget.report_seconds:.0f} s "
              f"of analysis per seed, 3x where it classifies)")
        return 0
    os.makedirs(args.out, exist_ok=True)
    write_json(spec_path, new)
    if args.continue_from:
        try:
            carried = continue_from(args.continue_from, args.out, new, [c for c, _ in all_cells])
        except StudyError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if carried:
            log(f"carried {len(carried)} analysed cell(s) from {args.continue_from}: {', '.join(carried)}")
            rows, total = plan(budget, run_cells)
    # started in the background (`cmd &` in a script), a process inherits SIGINT ignored: `kill -INT`
    # still stops the study at a checkpoint, as Ctrl-C does
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    deadline = time.time() + 60 * args.max_minutes if args.max_minutes else None
    log(f"study {args.out}: budget {budget.name}, {len(run_cells)} cell(s), about {total / 60:.0f} min left")
    try:
        stopped = _run_all(run_cells, budget, deadline, args, log, all_cells)
        with _SigintDeferred(log):
            study = write_outputs(budget, all_cells, args.out, args.seeds)
    except KeyboardInterrupt:
        log("interrupted (a cell in training wrote a checkpoint; one in analysis is analysed again); "
            "continue with the same command")
        return 130
    counts = {}
    for r in study["claims"]:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    log(f"wrote {os.path.join(args.out, 'study.md')}: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    if stopped:
        log(f"stopped after --max-minutes {args.max_minutes:g}; continue with the same command")
    return 0


if __name__ == "__main__":
    rc = main()
    if rc == 130:  # interrupted: no teardown of the analysis' threads (see _SigintDeferred)
        _flush_and_exit(rc)
    sys.exit(rc)
