"""Running the study: each cell trained (or resumed) by `python -m experiments.run` in a child
process, then analysed in this one (`jaxskills.report` for every seed, the claims' records), the
table rewritten after each cell. `--max-minutes` and Ctrl-C stop the cell in training at a
checkpoint, or its analysis between seeds; a rerun of the same command goes on from there.
"""
from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time

from jaxskills.analysis.study.matrix import (CLASSIFY_ENVS, NO_ESCAPE, analysis_path, cell_state, failed_path,
                                            write_json)
from jaxskills.analysis.study.tables import write_outputs
from jaxskills.jsonio import read_json
from jaxskills.train.rundir import last_row, last_step, read_metrics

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
    if os.path.exists(failed_path(cell)):
        os.remove(failed_path(cell))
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
    write_json(failed_path(cell), {"exit_code": rc, "reason": reason, "log": os.path.basename(logf)})
    log(f"  {cell.id} failed (exit {rc}): {reason}")
    return "failed"


def _poll(child, cell, cfg, deadline, stopped, log, quiet, t0):
    """One look at a training child: stop it at the deadline, show its progress. A child past its
    last env step is evaluating: stopped there it would have to compile again for the evaluation
    alone, so it finishes (seconds) instead."""
    step = last_step(cell.run_dir) or 0
    if deadline and time.time() > deadline and not stopped:
        if step >= cfg.total_steps:
            log(f"  --max-minutes reached: {cell.id} has trained all its env steps; letting its "
                f"evaluation finish")
        else:
            log(f"  --max-minutes reached: stopping {cell.id} at its next checkpoint")
            os.killpg(child.pid, signal.SIGINT)
    if not quiet:
        sps = step and last_row(cell.run_dir).get("steps_per_sec", 0)
        eta = (cfg.total_steps - step) / sps if sps else float("nan")
        left = ("evaluating" if step >= cfg.total_steps else "compiling or resuming" if not sps
                else f"ETA {_fmt_s(eta)}" if math.isfinite(eta) else "")
        msg = (f"  {cell.id}: {step:,}/{cfg.total_steps:,} env steps, {sps or 0:,.0f} steps/s, {left} "
               f"({_fmt_s(time.time() - t0)})")
        print(f"\r{msg:<100}", end="", file=sys.stderr, flush=True)


# --- analysing one cell ----------------------------------------------------------------------------
def analyse_cell(cell, cfg, budget, img_dir, log, between=lambda: None, deadline=None):
    """Report every seed of a finished cell (seed 0 last, with frames: its report.html stays) and
    keep per seed what the claims read. `between()` runs after each seed (`SigintDeferred.check`:
    a Ctrl-C stops the analysis there). The analysis file is written after each seed, with the
    seeds still to do as `pending`, so an analysis cut short (Ctrl-C, `deadline`) resumes at its
    next seed. None where the `deadline` (a time.time()) leaves no room for one more seed as long
    as the longest one so far."""
    from jaxskills.analysis import claims
    from jaxskills.analysis.report import make_report

    ev = read_json(os.path.join(cell.run_dir, "eval.json"))
    rows = read_metrics(cell.run_dir)
    step = last_step(cell.run_dir)
    per_seed = ev.get("per_seed") or [ev]
    opts = dict(budget.report)
    if cell.env not in CLASSIFY_ENVS:
        opts.update(NO_ESCAPE)
    prev = read_json(analysis_path(cell)) or {}
    resume = (prev.get("env_steps") == step and bool(prev.get("pending"))
              and len(prev.get("records") or ()) == len(per_seed))
    recs = list(prev["records"]) if resume else [None] * len(per_seed)
    seconds = dict(prev.get("seed_seconds", {})) if resume else {}
    # to do: every seed, or on resuming the pending ones and those whose report failed
    failed = prev.get("report_errors", {}) if resume else {}
    pending = [i for i in reversed(range(len(per_seed))) if not resume or i in prev["pending"] or str(i) in failed]
    errors = {}
    kept = len(per_seed) - len(pending)
    log(f"  analysing {cell.id}: {len(per_seed)} seed(s)"
        + (f" ({kept} kept from an analysis cut short)" if kept else ""))

    def result():
        return {"cell": cell.id, "env_steps": step, "seeds": list(range(len(per_seed))), "records": recs,
                "report_errors": errors, "pending": list(pending), "seed_seconds": seconds}

    for i in list(pending):
        longest = max(seconds.values(), default=0.0)
        if deadline and time.time() + longest > deadline:
            log(f"  --max-minutes: stopping {cell.id}'s analysis before seed {i} (a seed took up to "
                f"{longest:.0f}s); the next run goes on from there")
            return None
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
        seconds[str(i)] = time.time() - t
        pending.remove(i)
        write_json(analysis_path(cell), result())
        log(f"  analysed {cell.id} seed {i} in {seconds[str(i)]:.0f}s")
        between()
    frames = os.path.join(cell.run_dir, "report", "skills.png")
    if os.path.exists(frames):
        os.makedirs(img_dir, exist_ok=True)
        shutil.copyfile(frames, os.path.join(img_dir, f"skills_{cell.slug}.png"))
    return result()


class SigintDeferred:
    """While the study itself computes (the analysis: JAX, MuJoCo's offscreen renderer and
    matplotlib in this process), SIGINT only sets a flag, and `check()` raises KeyboardInterrupt at
    a point in Python between seeds: an exception unwound through that C code, and the interpreter's
    teardown behind it with its threads mid-call, can end in a segfault (exit 139) instead of 130.
    A second SIGINT exits at once with 130 (the next run redoes the seed that was in analysis)."""

    def __init__(self, log):
        self.log, self.hit, self.prev = log, False, None

    def _handler(self, signum, frame):
        if self.hit:
            self.log("interrupted again: stopping now; the next run redoes the seed in analysis")
            flush_and_exit(130)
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


def flush_and_exit(code):
    """Exit now without the interpreter's teardown (XLA's and the renderer's threads may be mid-call)."""
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def run_all(run_cells, budget, deadline, out, seeds, log, quiet=False, analyse=True, all_cells=()) -> bool:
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
            res = run_cell(cell, cfg, budget, deadline, log, quiet)
            if res == "stopped":
                return True
            if res == "failed":
                continue
        if analyse and not late():
            with SigintDeferred(log) as sigint:
                done = analyse_cell(cell, cfg, budget, os.path.join(out, "img"), log, sigint.check, deadline)
                write_outputs(budget, all_cells, out, seeds)  # a study cut short has its table
            if done is None:
                return True
    return late()


def run_study(budget, run_cells, all_cells, out, seeds, log, est_seconds, max_minutes=0.0, quiet=False,
              analyse=True) -> int:
    """Train and analyse `run_cells` (of the study's `all_cells`), then write the table; 0, or 130
    where a SIGINT or SIGTERM stopped it. `est_seconds`: the plan's estimate of what is left."""
    # started in the background (`cmd &` in a script), a process inherits SIGINT ignored: `kill -INT`
    # still stops the study at a checkpoint, as Ctrl-C does
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    # SIGTERM (`kill`, a scheduler's stop) is a SIGINT: by default it would end this process and
    # leave the cell's training child, in its own session, running on unsupervised
    prev_term = signal.signal(signal.SIGTERM, lambda signum, frame: signal.raise_signal(signal.SIGINT))
    try:
        return _run_study(budget, run_cells, all_cells, out, seeds, log, est_seconds, max_minutes, quiet,
                          analyse)
    finally:
        signal.signal(signal.SIGTERM, prev_term)


def _run_study(budget, run_cells, all_cells, out, seeds, log, est_seconds, max_minutes, quiet, analyse):
    deadline = time.time() + 60 * max_minutes if max_minutes else None
    log(f"study {out}: budget {budget.name}, {len(run_cells)} cell(s), about {est_seconds / 60:.0f} min left")
    study = None
    try:
        stopped = run_all(run_cells, budget, deadline, out, seeds, log, quiet, analyse, all_cells)
        with SigintDeferred(log):
            study = write_outputs(budget, all_cells, out, seeds)
    except KeyboardInterrupt:
        log("interrupted (a cell in training wrote a checkpoint; one in analysis goes on at its next seed); "
            "continue with the same command")
        # the table as the cells stand (unless the SIGINT came after it was written), so an export
        # after the stop (--export-trained) finds a cell that trained; a second SIGINT here exits
        if study is None:
            with SigintDeferred(log):
                write_outputs(budget, all_cells, out, seeds)
        return 130
    counts = {}
    for r in study["claims"]:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    log(f"wrote {os.path.join(out, 'study.md')}: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    if stopped:
        log(f"stopped after --max-minutes {max_minutes:g}; continue with the same command")
    return 0
