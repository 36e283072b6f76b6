"""`train(cfg, run_dir)`: the host loop around the fused trainer.

Python runs only between logging intervals: first one compiled call that fills the replay buffer
to min_replay (no row logged), then one per interval, each followed by metrics, checkpoints and
signals. `Run` is one session of a run: the run dir prepared or restored, the rows logged, the
checkpoint policy applied, SIGINT/SIGTERM turned into a clean stop. `train` drives it. What a run
dir holds and the resume rules: `jaxskills.train.rundir`, docs/RUNS.md.
"""
from __future__ import annotations

import dataclasses
import os
import signal
import socket
import sys
import threading
import time

import jax
import numpy as np

from jaxskills.envs.coverage import position_metrics
from jaxskills.jsonio import write_json
from jaxskills.train.checkpoint import Checkpointer
from jaxskills.train.config import Config, config_dict, resolve_auto, validate
from jaxskills.train.errors import ConfigError, Interrupted, NonFiniteError, RunError, StartupInterrupted
from jaxskills.train.evaluate import evaluate_seeds
from jaxskills.train.logging import MetricsLogger, Progress
from jaxskills.train.memory import check_memory, state_bytes
from jaxskills.train.rundir import (check_resume, code_commit, code_dirty, prepare_run_dir, read_run_info,
                                    report_staleness)
from jaxskills.train.trainer import Trainer

# NaN by design in an interval where no episode (option) ended (and the objective's `nan_metrics`,
# e.g. fresh_*, where no option ended)
NOT_LOSSES = ("ep_return", "ep_length", "mean_option_length")

AUTO_EVERY_INTERVAL_BYTES = 256e6  # CheckpointPolicy(every=None): every interval up to this state size
AUTO_CHECKPOINT_MINUTES = 5.0  # ... and beyond it every this many minutes of wall time


@dataclasses.dataclass(frozen=True)
class CheckpointPolicy:
    """When a run writes checkpoints and what they hold; one is always written at the end and on
    SIGINT/SIGTERM.

    every: env steps between checkpoints, rounded up to whole logging intervals (0: only at the
    end; None, the command line's default: every interval while the state is <= 256 MB, else
    every `minutes` or 5 minutes of wall time). minutes > 0: also one after the first interval
    ending that long after the previous one. keep: how many of the newest stay. buffer: the
    replay buffer in them (without it, resume is not exact)."""
    every: int | None = None
    minutes: float = 0.0
    keep: int = 3
    buffer: bool = True

    def problems(self) -> list:
        """One line per field out of range."""
        errs = []
        if not (self.every is None or (isinstance(self.every, int) and self.every >= 0)):
            errs.append(f"--checkpoint-every must be >= 0 env steps (0: only at the end), got {self.every}")
        if not (isinstance(self.minutes, (int, float)) and self.minutes >= 0):
            errs.append(f"--checkpoint-minutes must be >= 0 (0: no time-based checkpoints), got {self.minutes}")
        if not (isinstance(self.keep, int) and self.keep >= 1):
            errs.append(f"--keep-checkpoints must be >= 1, got {self.keep}")
        return errs

    def for_state(self, nbytes: float, interval_steps: int) -> CheckpointPolicy:
        """`every=None` made concrete for a state of `nbytes`: every interval while it is small,
        else by wall time."""
        if self.every is not None:
            return self
        if nbytes <= AUTO_EVERY_INTERVAL_BYTES:
            return dataclasses.replace(self, every=interval_steps)
        return dataclasses.replace(self, every=0, minutes=self.minutes or AUTO_CHECKPOINT_MINUTES)


def session_info() -> dict:
    """What run_info.json records of the session starting now."""
    import importlib.metadata as md

    vers = {}
    for p in ("jax", "jaxlib", "brax", "mujoco", "mujoco-mjx", "flax", "optax", "orbax-checkpoint",
              "numpy", "tensorboardX"):
        try:
            vers[p] = md.version(p)
        except md.PackageNotFoundError:
            vers[p] = None
    return {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "git_commit": code_commit(), "git_dirty": code_dirty(),
            "versions": vers, "python": sys.version.split()[0], "host": socket.gethostname(),
            "devices": [str(d) for d in jax.devices()], "argv": sys.argv,
            "xla_flags": os.environ.get("XLA_FLAGS", ""),  # with the GPU defaults `import jaxskills` adds
            "status": "running"}


def _non_finite(m, nan_ok=NOT_LOSSES):
    bad = [k for k, v in m.items() if k != "finite" and k not in nan_ok and not np.isfinite(v)]
    return sorted(bad, key=lambda k: ("loss" not in k, k)) or ["the network parameters or the transitions collected"]


def _interval_metrics(m: dict, num_seeds: int, nan_ok=NOT_LOSSES):
    """Host floats of one interval's metrics. With --num-seeds S > 1 each value is the mean over
    the seeds (finite: all of them; `nan_ok`: the seeds that have one, NaN if none) and
    `<name>_seeds` lists the S values."""
    if num_seeds == 1:
        return {k: v.item() for k, v in m.items()}, {}

    def mean(k, v):
        v = np.asarray(v, np.float64)
        if k in nan_ok:
            v = v[~np.isnan(v)]
            return float(np.mean(v)) if v.size else float("nan")
        return float(np.mean(v))

    out = {k: (bool(np.all(v)) if k == "finite" else mean(k, v)) for k, v in m.items()}
    return out, {f"{k}_seeds": [float(x) for x in np.asarray(v)] for k, v in m.items() if k != "finite"}


class Run:
    """One session of training `tr` in `run_dir` (None: nothing is written), used as a context
    manager: inside it SIGINT/SIGTERM (with a run dir, on the main thread) only set `signum`,
    and the run stops after the current interval with a checkpoint; leaving it puts the handlers
    back and closes the metrics log and the checkpointer. A signal before training starts (the
    first compile is C++ code, which a Python handler cannot interrupt) stops the run once that
    returns, nothing saved, the session recorded as interrupted.

    `start` prepares a new run dir or restores the newest checkpoint and compiles; `fill` fills
    the replay buffer; each `interval` trains one logging interval, logs it and saves as the
    policy says; `stop` and `finish` end the session."""

    def __init__(self, tr, run_dir=None, resume=False, overwrite=False, quiet=False,
                 policy: CheckpointPolicy = CheckpointPolicy(), cfg: Config | None = None):
        # cfg: this run's config where the trainer's programs serve several (e.g. another --seed)
        self.tr, self.cfg, self.run_dir = tr, cfg or tr.cfg, run_dir
        self.resume, self.overwrite, self.policy = resume, overwrite, policy
        self.n_envs, self.spc = tr.cfg.num_envs, tr.steps_per_chunk
        self.planned = (tr.fill_iters + tr.num_chunks * tr.iters_per_chunk) * self.n_envs
        self.progress = Progress(self.planned, quiet)
        self.cdict = config_dict(self.cfg)
        self.nan_ok = NOT_LOSSES + tuple(tr.objective.nan_metrics)
        self.info = self.logger = self.ckpt = self.state = None
        self.it = 0  # iterations done
        self.num_chunks = self.done = self.saved = 0  # intervals: planned, run and checkpointed this session
        self.rows = []  # this session's metric rows
        self.clock = {"train_seconds": 0.0, "checkpoint_seconds": 0.0}  # compiled calls incl. host reads; saves
        self.signum, self.training, self.evaluating = None, False, False
        self._handlers = {}

    # --- the session: signals, run_info.json ---------------------------------------------------
    def __enter__(self):
        if self.run_dir and threading.current_thread() is threading.main_thread():
            self._handlers = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, kind, exc, tb):
        if kind is not None and issubclass(kind, KeyboardInterrupt) and not self.training:
            # StartupInterrupted, or SIGINT's default where no handler is set
            self.end("interrupted", end_step=self.step,
                     signal=signal.Signals(getattr(exc, "signum", signal.SIGINT)).name)
        for s, h in self._handlers.items():
            signal.signal(s, h)
        for part in (self.logger, self.ckpt):
            if part:
                part.close()

    def _on_signal(self, signum, frame):
        if self.signum is None and self.evaluating:
            self.progress.message(f"got {signal.Signals(signum).name}: every env step is trained; "
                                  f"letting the evaluation finish")
        elif self.signum is None and self.training:
            self.progress.message(f"got {signal.Signals(signum).name}: stopping after the current interval "
                                  f"(with a checkpoint)")
        self.signum = signum

    @property
    def step(self) -> int:
        """Env steps done."""
        return self.it * self.n_envs

    @property
    def session(self) -> dict:
        return self.info["sessions"][-1] if self.info else {}

    def end(self, status: str, **kw) -> None:
        """Record this session's end in run_info.json (nothing without a run dir)."""
        if self.info:
            self.session.update({k: round(v, 2) for k, v in self.clock.items()})
            self.session.update(status=status, ended=time.strftime("%Y-%m-%dT%H:%M:%S%z"), **kw)
            write_json(os.path.join(self.run_dir, "run_info.json"), self.info)

    # --- start: the run dir, the state, the compiled programs -----------------------------------
    def start(self) -> None:
        tr = self.tr
        kept = self._write_records() if self.run_dir else {}
        self.state = tr.init_state(self.cfg.seed)  # --num-seeds > 1: the seeds stacked on a leading axis
        if self.run_dir:
            self.ckpt = Checkpointer(os.path.join(self.run_dir, "checkpoints"), self.policy.keep, self.policy.buffer)
            if self.resume:
                self._restore(kept)
            self.logger = MetricsLogger(self.run_dir, resume_step=self.step if self.resume else None)
            for note in self.logger.notes:
                self.progress.message(note)
        self._apply_policy()
        self.session.update(start_step=self.step)
        if self.it == 0 and self.planned != self.cfg.total_steps:
            self.progress.message(
                f"--total-steps {self.cfg.total_steps:,} rounded up to {self.planned:,}: the buffer's fill-up "
                f"and whole logging intervals of {self.spc:,} env steps (--log-every {self.cfg.log_every:,}, "
                f"--num-envs {self.n_envs})")
        self._fill = None
        if self.it < tr.total_iters and tr.needs_fill(self.state):
            self._fill = self._compiled(tr.train_fill, f"the buffer's fill-up ({tr.fill_iters} iterations x "
                                                       f"{self.n_envs} envs)")
        self._chunk = self._compiled(tr.train_chunk, f"the training step ({tr.iters_per_chunk} iterations x "
                                                     f"{self.n_envs} envs per call)")
        if self.signum is not None:
            raise StartupInterrupted(self.signum)
        self.training = True

    def _write_records(self) -> dict:
        """Prepare the run dir; write config.json and run_info.json with this session in it.
        Returns what config.json and run_info.json held on --resume (put back if no checkpoint
        restores)."""
        run_dir = self.run_dir
        prepare_run_dir(run_dir, self.resume, self.overwrite)
        kept = {n: open(os.path.join(run_dir, n), "rb").read() for n in ("config.json", "run_info.json")
                if self.resume and os.path.exists(os.path.join(run_dir, n))}
        self.info = {"config": self.cdict, "sessions": []}
        if self.resume:
            old = read_run_info(run_dir) or {}
            self.info["sessions"] = old.get("sessions", [])
            if "config_migrated" in old:  # load_config's note of a retired field's migration
                self.info["config_migrated"] = old["config_migrated"]
        write_json(os.path.join(run_dir, "config.json"), self.cdict)  # on resume: new total_steps
        self.info["sessions"].append({**session_info(), "schedule": self.tr.schedule,  # what --schedule auto
                                      "end_buffer_rows": self.tr.objective.end_rows})  # and 0 (auto) resolved to
        write_json(os.path.join(run_dir, "run_info.json"), self.info)
        return kept

    def _restore(self, kept: dict) -> None:
        """The newest usable checkpoint into the state; RunError (config.json and run_info.json
        put back as they were) where checkpoints exist and none is usable."""
        run_dir, cfg = self.run_dir, self.cfg
        had = self.ckpt.steps()
        got = self.ckpt.restore_latest(self.state, self.cdict)
        if got is None and had:
            for n, data in kept.items():
                with open(os.path.join(run_dir, n) + ".tmp", "wb") as f:
                    f.write(data)
                os.replace(os.path.join(run_dir, n) + ".tmp", os.path.join(run_dir, n))
            raise RunError(f"--resume {run_dir}: none of the checkpoints {had} is usable "
                           f"(see above); nothing in the run dir was changed")
        if got is None:
            self.progress.message(f"--resume {run_dir} ({cfg.algo} on {cfg.env}): no checkpoint yet, "
                                  f"starting from the beginning")
            return
        step, self.state, meta = got
        if step % self.n_envs:
            raise RunError(f"--resume: checkpoint step {step} is not a multiple of --num-envs ({self.n_envs})")
        self.it = step // self.n_envs
        self.progress.message(f"resumed {run_dir} ({cfg.algo} on {cfg.env}) at env step {step:,}")
        if not meta.get("has_buffer", True) and self.it < self.tr.total_iters:
            self.progress.message(f"the checkpoint has no replay buffer (--no-checkpoint-buffer): "
                                  f"updates resume once {cfg.min_replay:,} new rows are in it")
        # eval.json (an earlier end's, if any) stays until the new end's replaces it; its
        # env_step says which checkpoint it evaluated

    def _apply_policy(self) -> None:
        """The checkpoint policy made concrete for this state: `_every` (intervals between
        checkpoints, None: not by count) and `_minutes`."""
        p = self.policy
        if p.every is None:
            nbytes = state_bytes(self.state, p.buffer)
            p = p.for_state(nbytes, self.spc)
            if self.ckpt:
                self.progress.message(f"checkpoints ({nbytes / 1e6:,.0f} MB): " + (
                    "every logging interval" if p.every else f"every {p.minutes:g} min")
                    + ", at the end and on SIGINT/SIGTERM")
        self._every = max(1, -(-p.every // self.spc)) if p.every else None
        self._minutes = p.minutes
        self._last_save = time.time()

    def _compiled(self, fn, what):
        t = time.time()
        prog = fn.lower(self.state).compile()
        t = time.time() - t
        self.session["compile_seconds"] = round(self.session.get("compile_seconds", 0.0) + t, 2)
        self.progress.exclude(t)  # not training time
        self.progress.message(f"compiled {what} in {t:.1f}s")
        return prog

    # --- training -------------------------------------------------------------------------------
    def fill(self) -> None:
        """Env steps alone until the buffer holds min_replay rows (where it does not); then plan
        the intervals that reach total_steps (a fresh run: at least one past the fill)."""
        tr = self.tr
        self.progress.update(self.step, {})
        if self._fill:
            t0 = time.time()
            self.state, ok = self._fill(self.state)
            self.clock["train_seconds"] += time.time() - t0
            if not bool(jax.device_get(ok).all()):
                self._non_finite("observations or rewards", self.it, self.it + tr.fill_iters)
            self.it += tr.fill_iters
            self.progress.message(f"filled the buffer: {tr.fill_iters * self.n_envs:,} env steps in "
                                  f"{time.time() - t0:.1f}s")
        self.num_chunks = max(-(-(tr.total_iters - self.it) // tr.iters_per_chunk), int(not self.resume))
        self.end_step = (self.it + self.num_chunks * tr.iters_per_chunk) * self.n_envs

    def interval(self) -> dict:
        """One logging interval: train, check, log; a checkpoint where the policy says (or at the
        last interval). Returns its row."""
        ipc = self.tr.iters_per_chunk
        t0 = time.time()
        self.state, m = self._chunk(self.state)
        m, per_seed = _interval_metrics(jax.device_get(m), self.cfg.num_seeds, self.nan_ok)
        dt = time.time() - t0
        self.clock["train_seconds"] += dt
        if not m["finite"]:
            self._non_finite(", ".join(_non_finite(m, self.nan_ok)), self.it, self.it + ipc)
        self.it += ipc
        self.done += 1
        row = {"env_steps": self.step, **{k: (bool(v) if k == "finite" else float(v)) for k, v in m.items()},
               "steps_per_sec": self.spc / dt, "updates_per_sec": m["updates"] / dt, "time": time.time()}
        row.update(per_seed)
        self.rows.append(row)
        if self.logger:
            self.logger.log(row)
        self.progress.update(self.step, row)
        due = (self._every and self.done % self._every == 0) or \
            (self._minutes and time.time() - self._last_save >= 60 * self._minutes)
        if self.done == self.num_chunks or due:
            self.save()
        return row

    def save(self) -> None:
        """A checkpoint of the state now (nothing without a run dir)."""
        if self.ckpt:
            self._last_save = time.time()
            self.ckpt.save(self.step, self.state, self.cdict)
            self.clock["checkpoint_seconds"] += time.time() - self._last_save
            self.saved = self.done

    def _non_finite(self, what, first, last):
        n = self.n_envs
        good = f"newest checkpoint: env step {max(self.ckpt.steps()):,}" if self.ckpt and self.ckpt.steps() \
            else "no checkpoint was written yet"
        msg = (f"non-finite {what} in env steps {first * n + 1:,}-{last * n:,} "
               f"(interval ending at env step {last * n:,}); stopped, {good}")
        self.end("non-finite", end_step=first * n, error=msg)
        raise NonFiniteError(msg)

    # --- the end ---------------------------------------------------------------------------------
    def stop(self):
        """Before the planned end (a signal: `Interrupted`; the test hook `stop_after_chunks`): a
        checkpoint of where it is. Returns train()'s tuple without an evaluation."""
        if self.saved < self.done:
            self.save()
        if self.signum is not None:
            self.end("interrupted", end_step=self.step, signal=signal.Signals(self.signum).name)
            raise Interrupted(self.signum, self.step, self.run_dir)
        self.end("stopped", end_step=self.step)
        self.progress.message(f"stopped at env step {self.step:,}; continue with --resume {self.run_dir}")
        return self.tr, self.state, self.rows, None

    def finish(self, evaluate: bool = True):
        """After the last interval: eval.json (unless `evaluate` is False) and the session's end.
        Called inside the session, so a signal during the evaluation (compiled code, which a
        Python handler cannot cut short) lets it finish and write eval.json. Returns train()'s
        tuple."""
        if not evaluate:
            self.end("finished", end_step=self.end_step, evaluated=False)
            return self.tr, self.state, self.rows, None
        self.evaluating = True
        ev = {**evaluate_seeds(self.tr, self.state, position_metrics), "env_step": self.end_step}  # the checkpoint it evaluates
        if self.run_dir:
            write_json(os.path.join(self.run_dir, "eval.json"), ev)  # atomic: the old one until this is complete
            self.end("finished", end_step=self.end_step, eval_step=self.end_step)
            self.progress.message(f"done: results in {self.run_dir} (config.json, metrics.jsonl, eval.json, tb/, "
                                  f"checkpoints/)")
            stale = report_staleness(self.run_dir)
            if stale:  # a report of an earlier end of an extended run (said even with --quiet)
                print(stale, file=sys.stderr, flush=True)
        return self.tr, self.state, self.rows, ev


def trainer_for(cfg: Config, run_dir=None, resume=False, checkpoints=CheckpointPolicy(), trainer=None):
    """The checks before anything is written or allocated, then the Trainer: --resume against
    the run dir, the config (where `trainer` is None: one given was built from a validated
    config) and the checkpoint policy, then the memory the state needs."""
    if resume and run_dir:  # before validation: a --total-steps below the run's step is the problem
        check_resume(run_dir, cfg)
    errs = list(checkpoints.problems())
    if trainer is None:
        try:
            validate(cfg)
        except ConfigError as e:
            errs = str(e).splitlines() + errs
    if errs:
        raise ConfigError("\n".join(errs))
    if trainer is None:
        try:  # before the run dir: what only the built env can tell (e.g. --schedule interleave's substeps)
            trainer = Trainer(resolve_auto(cfg))  # config.json records the layout this machine trains in
        except ValueError as e:
            raise ConfigError(str(e)) from None
    check_memory(trainer, checkpoints=bool(run_dir))
    return trainer


def train(cfg: Config, run_dir: str | None = None, *, resume: bool = False, overwrite: bool = False,
          quiet: bool = False, checkpoints: CheckpointPolicy = CheckpointPolicy(), trainer=None,
          evaluate: bool = True, stop_after_chunks: int | None = None):
    """Train; returns (trainer, final TrainState, this session's metric rows, eval dict or None).

    SIGINT/SIGTERM stop it after the current interval with a checkpoint (`Interrupted`); a
    non-finite loss or parameter raises `NonFiniteError` before anything of that interval is
    logged or saved. trainer: one built by the caller (its config validated there).
    stop_after_chunks: test hook, stop (with a checkpoint) after that many intervals."""
    tr = trainer_for(cfg, run_dir, resume, checkpoints, trainer)
    own = resolve_auto(cfg) if trainer is not None else None  # a given trainer: its programs, this seed
    if own is not None and tr.cfg.obs_mean:  # and the observation statistics it applies
        own = dataclasses.replace(own, obs_mean=tr.cfg.obs_mean, obs_std=tr.cfg.obs_std)
    with Run(tr, run_dir, resume, overwrite, quiet, checkpoints, own) as run:
        run.start()
        run.fill()
        pace = float(os.environ.get("JAXSKILLS_PACE_S", "0") or 0)  # a pause per interval: tests signal mid-run
        while run.done < run.num_chunks and run.signum is None and run.done != stop_after_chunks:
            run.interval()
            if pace:
                time.sleep(pace)
        if run.done < run.num_chunks:
            return run.stop()
        return run.finish(evaluate)
