"""`train(cfg, run_dir)`: the host loop around the fused trainer.

Python runs only between logging intervals: first one compiled call that fills the replay buffer
to min_replay (no row logged), then one per interval, each followed by metrics, checkpoints and
signals. Run dir layout and resume rules: docs/RUNS.md.

    config.json      the full Config (what --resume reads)
    run_info.json    config, and per session: versions, git commit, argv, start/end step, status,
                     what auto settings resolved to (schedule, end_buffer_rows)
    metrics.jsonl    one row per logging interval      tb/   the same scalars for TensorBoard
    checkpoints/     orbax, one dir per env step, last K kept
    eval.json        deterministic evaluation at the end
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import jax
import numpy as np

from jaxskills.analysis.coverage import position_metrics
from jaxskills.jsonio import read_json, write_json
from jaxskills.train.checkpoint import Checkpointer
from jaxskills.train.config import Config, _validate_types, resolve_auto, validate
from jaxskills.train.evaluate import evaluate_seeds
from jaxskills.train.logging import MetricsFileError, MetricsLogger, Progress, parse_metrics
from jaxskills.train.migrate import migrate_run_dir

# NaN by design in an interval where no episode (option) ended (and the objective's `nan_metrics`,
# e.g. fresh_*, where no option ended)
NOT_LOSSES = ("ep_return", "ep_length", "mean_option_length")


class ConfigError(ValueError):
    """Bad flags or run dir: one line per problem (the CLI prints them, exit code 2)."""


def require_run_dir(path: str, flag: str) -> None:
    """One-line ConfigError naming `flag` unless `path` holds a run's config.json."""
    if not os.path.exists(os.path.join(path, "config.json")):
        raise ConfigError(f"{flag} {path}: no config.json there (not a run dir)")


class RunError(RuntimeError):
    """The run cannot go on: no usable checkpoint (exit code 3)."""


class NonFiniteError(RunError):
    """A loss or parameter became NaN/Inf (exit code 3); the newest checkpoint is the last good one."""


class StartupInterrupted(KeyboardInterrupt):
    """SIGINT/SIGTERM before training started (start-up, compilation): nothing to checkpoint."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class Interrupted(Exception):
    """SIGINT/SIGTERM: a checkpoint was written (if any interval ran) and the run stopped."""

    def __init__(self, signum: int, step: int, run_dir: str):
        self.signum, self.step, self.run_dir = signum, step, run_dir
        self.where = (f"stopped by {signal.Signals(signum).name} at env step {step:,} "
                      f"({'checkpoint written' if step else 'nothing to checkpoint yet'})")
        super().__init__(f"{self.where}; continue with --resume {run_dir}")


def config_dict(cfg: Config) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def load_config(run_dir: str) -> Config:
    """The Config in run_dir/config.json, retired fields migrated (train/migrate.py); a file that
    is not one (unreadable, not JSON, a value of the wrong type) is a one-line ConfigError naming it."""
    path = os.path.join(run_dir, "config.json")
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except (OSError, ValueError) as e:
        raise ConfigError(f"{path}: not a readable run config ({_short(e)})") from None
    if not isinstance(d, dict):
        raise ConfigError(f"{path}: not a run config (a JSON {type(d).__name__}, not an object)")
    d = migrate_run_dir(run_dir)  # retired fields: config.json rewritten once
    names = {f.name for f in dataclasses.fields(Config)}
    d = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names}
    d.setdefault("flat_params", False)  # runs from before the field: per-leaf parameters
    cfg = Config(**d)
    errs = []
    _validate_types(cfg, lambda ok, msg: ok or errs.append(msg))
    if errs:
        raise ConfigError(f"{path}: not a run config ({errs[0]})")
    return cfg


def _short(e: Exception) -> str:
    s = str(e).strip()
    return (s.splitlines()[0] if s else type(e).__name__)[:160]


def read_run_info(run_dir: str) -> dict | None:
    """run_dir/run_info.json (None: none there); one that is not a run's record is a one-line
    ConfigError (resuming would replace its sessions' history)."""
    path = os.path.join(run_dir, "run_info.json")
    if not os.path.exists(path):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            info = json.load(f)
    except (OSError, ValueError) as e:
        info, why = None, _short(e)
    else:
        why = "no list of sessions"
    if not (isinstance(info, dict) and isinstance(info.get("sessions"), list)):
        raise ConfigError(f"{path}: not a run's record ({why}); nothing was changed: repair it, or move it "
                          f"away to resume with a new record")
    return info


def eval_step(run_dir: str) -> int | None:
    """The env step whose state run_dir/eval.json evaluates (its own `env_step`; for runs from
    before that key, the end step of the last session that finished with an evaluation), or
    None: no readable eval.json."""
    ev = read_json(os.path.join(run_dir, "eval.json"))
    if not isinstance(ev, dict):
        return None
    if isinstance(ev.get("env_step"), int):
        return ev["env_step"]
    info = read_json(os.path.join(run_dir, "run_info.json")) or {}
    for s in reversed(info.get("sessions") or []):
        if isinstance(s, dict) and s.get("status") == "finished" and s.get("evaluated", True):
            return s.get("end_step")
    return None


def _not_writable(path: str) -> str | None:
    """The first of path (or, while it does not exist, its nearest existing parent) that this
    process may not write, else None (os.access: a read-only mount, permissions)."""
    p = os.path.abspath(path)
    while not os.path.exists(p) and os.path.dirname(p) != p:
        p = os.path.dirname(p)
    if os.path.isdir(p) and not os.access(p, os.W_OK | os.X_OK):
        return p
    return None


def require_writable(run_dir: str, what: str, files=()) -> None:
    """One-line ConfigError naming the path where `run_dir` (or one of `files` in it, where they
    exist) cannot be written."""
    bad = _not_writable(run_dir)
    for n in files:
        f = os.path.join(run_dir, n)
        if bad is None and os.path.exists(f) and not os.access(f, os.W_OK):
            bad = f
    if bad:
        raise ConfigError(f"{what} {run_dir}: {bad} is not writable (read-only or no permission)")


def _git(*args):
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        r = subprocess.run(["git", "-C", here, *args], capture_output=True, text=True, timeout=5)
        return r.stdout.strip() if r.returncode == 0 else None
    except Exception:  # noqa: BLE001
        return None


def session_info() -> dict:
    import importlib.metadata as md

    vers = {}
    for p in ("jax", "jaxlib", "brax", "mujoco", "mujoco-mjx", "flax", "optax", "orbax-checkpoint",
              "numpy", "tensorboardX"):
        try:
            vers[p] = md.version(p)
        except md.PackageNotFoundError:
            vers[p] = None
    commit = _git("rev-parse", "HEAD")
    dirty = None if commit is None else bool(_git("status", "--porcelain", "--untracked-files=no"))
    return {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "git_commit": commit, "git_dirty": dirty,
            "versions": vers, "python": sys.version.split()[0], "host": socket.gethostname(),
            "devices": [str(d) for d in jax.devices()], "argv": sys.argv,
            "xla_flags": os.environ.get("XLA_FLAGS", ""),  # with the GPU defaults `import jaxskills` adds
            "status": "running"}


# what a run dir may hold, all written by this project: --overwrite deletes these and nothing else
RUN_FILES = ("config.json", "run_info.json", "metrics.jsonl", "eval.json", "summary.json", "report.html",
             "finetune.json", "comparison.json", "comparison.png")
RUN_DIRS = ("tb", "checkpoints", "checkpoints_unusable", "report")
RUN_SUBRUNS = ("baseline",)  # a finetune run's SAC from scratch: a run dir of its own


def _is_run_dir(d) -> bool:
    """Whether `d` is recognisably a run dir of this project: its run_info.json is a run's record
    or its config.json a run config (not merely a file of that name)."""
    info = read_json(os.path.join(d, "run_info.json"))
    if isinstance(info, dict) and isinstance(info.get("sessions"), list) and isinstance(info.get("config"), dict):
        return True
    cfg = read_json(os.path.join(d, "config.json"))
    if not (isinstance(cfg, dict) and {"algo", "env", "seed", "total_steps", "num_envs"} <= set(cfg)):
        return False  # some other tool's config.json
    try:
        load_config(d)
        return True
    except (ConfigError, TypeError):
        return False


def _foreign(d) -> list[str]:
    """What in run dir `d` this project did not write (relative paths)."""
    out = []
    for e in sorted(os.scandir(d), key=lambda e: e.name):
        name = e.name[:-4] if e.name.endswith(".tmp") else e.name  # a write cut short
        if e.is_dir(follow_symlinks=False):
            if name in RUN_DIRS:
                continue
            if name in RUN_SUBRUNS and _is_run_dir(e.path):
                out += [f"{e.name}/{x}" for x in _foreign(e.path)]
                continue
            out.append(e.name + "/")
        elif not (name in RUN_FILES and e.is_file(follow_symlinks=False)):
            out.append(e.name)
    return out


def check_run_dir(run_dir: str, resume: bool, overwrite: bool) -> bool:
    """ConfigError unless `run_dir` may be used as asked: a new or empty dir, --resume of a run,
    or --overwrite of a run dir. Writes nothing; returns whether it exists and is not empty."""
    exists = os.path.isdir(run_dir) and any(os.scandir(run_dir))
    if resume and overwrite:
        raise ConfigError("--resume and --overwrite exclude each other")
    if resume:
        require_run_dir(run_dir, "--resume")
        require_writable(run_dir, "--resume", ("config.json", "run_info.json", "metrics.jsonl", "checkpoints", "tb"))
        return exists
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise ConfigError(f"run dir {run_dir} is a file, not a directory")
    if exists and not overwrite:
        raise ConfigError(f"run dir {run_dir} exists: pass --resume {run_dir} to continue it "
                              f"or --overwrite to delete it and start again")
    if exists and not _is_run_dir(run_dir):
        raise ConfigError(f"--overwrite: {run_dir} is not empty and does not look like a run dir "
                          f"(no run_info.json or config.json of a run); refusing to delete anything")
    if exists:
        foreign = _foreign(run_dir)
        if foreign:
            more = f" and {len(foreign) - 5} more" if len(foreign) > 5 else ""
            raise ConfigError(f"--overwrite: {run_dir} also holds {', '.join(foreign[:5])}{more}, which no run "
                              f"writes; refusing to delete anything (move those away first)")
    require_writable(run_dir, "run dir", RUN_FILES)
    return exists


def prepare_run_dir(run_dir: str, resume: bool, overwrite: bool) -> None:
    """`check_run_dir`, then (a new run) with --overwrite delete what the old run wrote (the
    entries `_foreign` allows, nothing else), and create the dir."""
    exists = check_run_dir(run_dir, resume, overwrite)
    if resume:
        return
    if exists:
        for e in list(os.scandir(run_dir)):
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.remove(e.path)
    os.makedirs(run_dir, exist_ok=True)


def planned_steps(cfg: Config) -> tuple[int, int]:
    """(env steps per logging interval, the env steps a run must reach): --total-steps rounded up
    to whole iterations of --num-envs (a fresh run also ends on a whole logging interval past the
    buffer's fill-up, so it may go beyond)."""
    n = max(cfg.num_envs, 1)
    return max(1, cfg.log_every // n) * n, -(-max(cfg.total_steps, 0) // n) * n


def newest_checkpoint_step(run_dir: str) -> int | None:
    """Env step of the newest checkpoint directory in run_dir/checkpoints (None: none yet)."""
    d = os.path.join(run_dir, "checkpoints")
    steps = [int(n) for n in os.listdir(d) if n.isdigit()] if os.path.isdir(d) else []
    return max(steps) if steps else None


def report_staleness(run_dir, page_dir=None) -> str | None:
    """One line where the report of `run_dir` (summary.json in `page_dir`, default the run dir)
    describes another checkpoint than the run's newest (the run went on, or was extended, after
    it was written) or cannot be read; None where it describes the newest (or there is none).
    The loop, the report and the study call it wherever they read a report."""
    path = os.path.join(page_dir or run_dir, "summary.json")
    if not os.path.exists(path):
        return None
    s = read_json(path)
    newest = newest_checkpoint_step(run_dir)
    if not isinstance(s, dict) or not isinstance(s.get("checkpoint_step"), int):
        return f"{path}: unreadable; run python -m jaxskills.report {run_dir} again"
    if newest is not None and s["checkpoint_step"] != newest:
        return (f"{path}: stale: the report describes the checkpoint at env step {s['checkpoint_step']:,}, "
                f"the run's newest is at {newest:,}; run python -m jaxskills.report {run_dir} again")
    return None


def check_resume(run_dir: str, cfg: Config) -> None:
    """Before --resume compiles or writes anything: one-line ConfigError where the (new)
    --total-steps is below the run's newest checkpoint, or where the run is finished already."""
    read_run_info(run_dir)  # a record that is not one: refused before it is replaced
    try:
        parse_metrics(os.path.join(run_dir, "metrics.jsonl"))  # rows after a bad line: refused
    except MetricsFileError as e:
        raise ConfigError(f"--resume {run_dir}: {e}") from None
    step = newest_checkpoint_step(run_dir)
    if step is None:
        return
    _, total = planned_steps(cfg)
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            recorded = int(json.load(f).get("total_steps", cfg.total_steps))
    except (OSError, ValueError, TypeError):
        recorded = cfg.total_steps
    # a run may end past its --total-steps (the fill-up, whole intervals): only a smaller
    # --total-steps than the run's own can be below where it is
    if cfg.total_steps < recorded and total < step:
        raise ConfigError(f"--resume {run_dir}: the run is at env step {step:,}; --total-steps "
                          f"{cfg.total_steps:,} is below it (give more to extend the run)")
    if total <= step and eval_step(run_dir) == step:  # eval.json evaluates the newest checkpoint
        raise ConfigError(f"--resume {run_dir}: the run finished at env step {step:,} (eval.json "
                          f"written); give --total-steps above {step:,} to extend it")


AUTO_EVERY_INTERVAL_BYTES = 256e6  # checkpoint_every=None: every interval up to this state size
AUTO_CHECKPOINT_MINUTES = 5.0  # ... and beyond it every this many minutes of wall time


def _state_bytes(ts, with_buffer=True) -> int:
    """Bytes of a TrainState, or of its shapes (`Trainer.state_template`)."""
    parts = ts if with_buffer else ts.replace(buffer=ts.buffer.replace(data=()))
    return int(sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(parts)))


def _fmt_bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{n / 1e3:,.1f} kB"


def available_memory(devices=None) -> tuple[int | None, str]:
    """(bytes free for the training state, where): the accelerators' free memory where jax reports
    it (bytes_limit - bytes_in_use, summed over `devices`), else the host's MemAvailable
    (/proc/meminfo; os.sysconf's free pages elsewhere). None where neither is known."""
    devs = devices or jax.local_devices()[:1]
    if devs[0].platform != "cpu":
        try:
            stats = [d.memory_stats() or {} for d in devs]
            if all("bytes_limit" in st for st in stats):
                free = sum(st["bytes_limit"] - st.get("bytes_in_use", 0) for st in stats)
                return int(free), f"{devs[0].platform.upper()} memory ({len(devs)} device(s))"
        except Exception:  # noqa: BLE001 - a backend without memory_stats: the host's figure
            pass
    return host_memory()


def host_memory() -> tuple[int | None, str]:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "host memory (MemAvailable)"
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"), "host memory (free pages)"
    except (ValueError, OSError, AttributeError):
        return None, "host memory"


def check_memory(tr, checkpoints: bool = True) -> None:
    """Before anything is allocated: a one-line ConfigError where the training state (from its
    shapes; networks, optimisers, env states and the replay buffer of every seed) cannot fit in
    the memory free on the device, or on the host that checkpoints copy it to. An allocation
    that cannot be met may otherwise hang or be killed with nothing saved."""
    tmpl = tr.state_template()
    need = _state_bytes(tmpl)
    buf = need - _state_bytes(tmpl, with_buffer=False)
    nd = tr.cfg.devices or jax.local_device_count()
    places = [available_memory(jax.local_devices()[:nd])]
    if checkpoints and places[0][1].startswith(("GPU", "TPU")):
        places.append(host_memory())
    for free, where in places:
        if free is not None and need > free:
            c = tr.cfg
            seeds = f" x --num-seeds {c.num_seeds}" if c.num_seeds > 1 else ""
            what = f"--buffer-size {c.buffer_size:,}" if 2 * buf >= need else \
                f"--num-envs {c.num_envs:,}, --num-seeds {c.num_seeds}"
            raise ConfigError(
                f"{what}: the training state needs {_fmt_bytes(need)} ({_fmt_bytes(buf)} "
                f"of it the replay buffer: {c.buffer_size:,} rows{seeds}), more than the {_fmt_bytes(free)} of "
                f"{where} free; lower {what.split()[0]}{' or --num-seeds' if c.num_seeds > 1 else ''}")


def _check_loop_args(cfg, checkpoint_every, keep_checkpoints, checkpoint_minutes=0.0):
    errs = []
    try:
        validate(cfg)
    except ValueError as e:
        errs += str(e).splitlines()
    if not (checkpoint_every is None or (isinstance(checkpoint_every, int) and checkpoint_every >= 0)):
        errs.append(f"--checkpoint-every must be >= 0 env steps (0: only at the end), got {checkpoint_every}")
    if not (isinstance(checkpoint_minutes, (int, float)) and checkpoint_minutes >= 0):
        errs.append(f"--checkpoint-minutes must be >= 0 (0: no time-based checkpoints), got {checkpoint_minutes}")
    if not (isinstance(keep_checkpoints, int) and keep_checkpoints >= 1):
        errs.append(f"--keep-checkpoints must be >= 1, got {keep_checkpoints}")
    if errs:
        raise ConfigError("\n".join(errs))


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


def train(cfg: Config, run_dir: str | None = None, resume: bool = False, overwrite: bool = False,
          quiet: bool = False, checkpoint_every: int | None = None, keep_checkpoints: int = 3,
          checkpoint_buffer: bool = True, stop_after_chunks: int | None = None, trainer=None,
          evaluate: bool = True, checkpoint_minutes: float = 0.0):
    """Train; returns (trainer, final TrainState, this session's metric rows, eval dict or None).

    checkpoint_every: env steps between checkpoints (0: only at the end; rounded up to whole
    logging intervals; None, the command line's default: every interval while the state is <= 256 MB, else every
    `checkpoint_minutes` or 5 minutes of wall time); checkpoint_minutes > 0 also writes one after the
    first interval ending that long after the previous one. One is always written at the end and
    on SIGINT/SIGTERM (which then raise
    `Interrupted`). A non-finite loss or parameter raises `NonFiniteError` before anything of
    that interval is logged or saved. stop_after_chunks: test hook, stop (with a checkpoint)."""
    from jaxskills.train.trainer import Trainer

    if resume and run_dir:  # before validation: a --total-steps below the run's step is the problem
        check_resume(run_dir, cfg)
    _check_loop_args(cfg, checkpoint_every, keep_checkpoints, checkpoint_minutes)
    cfg = resolve_auto(cfg)  # config.json records the layout this machine trains in
    try:  # before the run dir: what only the built env can tell (e.g. --schedule interleave's substeps)
        tr = trainer or Trainer(cfg)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    check_memory(tr, checkpoints=bool(run_dir))
    cdict = config_dict(cfg)
    logger = ckpt = info = None
    if run_dir:
        prepare_run_dir(run_dir, resume, overwrite)
        info_path = os.path.join(run_dir, "run_info.json")
        # on --resume, what config.json and run_info.json held: put back if no checkpoint restores
        kept = {n: open(os.path.join(run_dir, n), "rb").read() for n in ("config.json", "run_info.json")
                if resume and os.path.exists(os.path.join(run_dir, n))}
        info = {"config": cdict, "sessions": []}
        if resume:
            old = read_run_info(run_dir) or {}
            info["sessions"] = old.get("sessions", [])
            if "config_migrated" in old:  # load_config's note of a retired field's migration
                info["config_migrated"] = old["config_migrated"]
        write_json(os.path.join(run_dir, "config.json"), cdict)  # on resume: new total_steps
        info["sessions"].append({**session_info(), "schedule": tr.schedule,  # what --schedule auto and
                                 "end_buffer_rows": tr.objective.end_rows})  # 0 (auto) resolved to
        write_json(info_path, info)
    sess = info["sessions"][-1] if info else {}

    clock = {"train_seconds": 0.0, "checkpoint_seconds": 0.0}  # compiled calls incl. their host reads; saves

    def end_session(status, **kw):
        if info:
            sess.update({k: round(v, 2) for k, v in clock.items()})
            sess.update(status=status, ended=time.strftime("%Y-%m-%dT%H:%M:%S%z"), **kw)
            write_json(os.path.join(run_dir, "run_info.json"), info)

    spc, n_envs = tr.steps_per_chunk, cfg.num_envs
    planned = (tr.fill_iters + tr.num_chunks * tr.iters_per_chunk) * n_envs
    prog = Progress(planned, quiet)
    start_it = 0  # iterations done
    # SIGINT/SIGTERM: during start-up and the first compile (C++ code, which a Python signal
    # handler cannot interrupt) the run stops once it returns, nothing to save yet, the session
    # recorded as interrupted; from then on after the current interval, with a checkpoint
    stop = {"sig": None, "training": False}

    def handler(signum, frame):
        if stop["sig"] is None and stop["training"]:
            prog.message(f"got {signal.Signals(signum).name}: stopping after the current interval "
                         f"(with a checkpoint)")
        stop["sig"] = signum

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)} \
        if run_dir and threading.current_thread() is threading.main_thread() else {}
    try:
        ts = tr.init_state(cfg.seed)  # --num-seeds > 1: the seeds stacked on a leading axis
        if run_dir:
            ckpt = Checkpointer(os.path.join(run_dir, "checkpoints"), keep_checkpoints, checkpoint_buffer)
            if resume:
                had = ckpt.steps()
                got = ckpt.restore_latest(ts, cdict)
                if got is None and had:
                    for n, data in kept.items():
                        with open(os.path.join(run_dir, n) + ".tmp", "wb") as f:
                            f.write(data)
                        os.replace(os.path.join(run_dir, n) + ".tmp", os.path.join(run_dir, n))
                    raise RunError(f"--resume {run_dir}: none of the checkpoints {had} is usable "
                                   f"(see above); nothing in the run dir was changed")
                if got is not None:
                    step, ts, meta = got
                    if step % n_envs:
                        raise RunError(f"--resume: checkpoint step {step} is not a multiple of --num-envs "
                                       f"({n_envs})")
                    start_it = step // n_envs
                    prog.message(f"resumed {run_dir} ({cfg.algo} on {cfg.env}) at env step {step:,}")
                    if not meta.get("has_buffer", True) and start_it < tr.total_iters:
                        prog.message(f"the checkpoint has no replay buffer (--no-checkpoint-buffer): "
                                     f"updates resume once {cfg.min_replay:,} new rows are in it")
                else:
                    prog.message(f"--resume {run_dir} ({cfg.algo} on {cfg.env}): no checkpoint yet, "
                                 f"starting from the beginning")
                # eval.json (an earlier end's, if any) stays until the new end's replaces it; its
                # env_step says which checkpoint it evaluated
            logger = MetricsLogger(run_dir, resume_step=start_it * n_envs if resume else None)
            for note in logger.notes:
                prog.message(note)
        if checkpoint_every is None:  # auto: every interval while checkpoints are small, else by time
            nbytes = _state_bytes(ts, checkpoint_buffer)
            if nbytes <= AUTO_EVERY_INTERVAL_BYTES:
                checkpoint_every = spc
            elif not checkpoint_minutes:
                checkpoint_minutes = AUTO_CHECKPOINT_MINUTES
            if ckpt:
                prog.message(f"checkpoints ({nbytes / 1e6:,.0f} MB): " + (
                    "every logging interval" if checkpoint_every else f"every {checkpoint_minutes:g} min")
                    + ", at the end and on SIGINT/SIGTERM")
        every = max(1, -(-checkpoint_every // spc)) if checkpoint_every else None
        last_save = [time.time()]
        sess.update(start_step=start_it * n_envs)
        if start_it == 0 and planned != cfg.total_steps:
            prog.message(f"--total-steps {cfg.total_steps:,} rounded up to {planned:,}: the buffer's "
                         f"fill-up and whole logging intervals of {spc:,} env steps (--log-every "
                         f"{cfg.log_every:,}, --num-envs {n_envs})")

        def compiled(fn, ts, what):
            t = time.time()
            prog_ = fn.lower(ts).compile()
            t = time.time() - t
            sess["compile_seconds"] = round(sess.get("compile_seconds", 0.0) + t, 2)
            prog.exclude(t)  # not training time
            prog.message(f"compiled {what} in {t:.1f}s")
            return prog_

        fill = start_it < tr.total_iters and tr.needs_fill(ts)
        if fill:
            fill = compiled(tr.train_fill, ts, f"the buffer's fill-up ({tr.fill_iters} iterations x "
                                               f"{n_envs} envs)")
        chunk = compiled(tr.train_chunk, ts, f"the training step ({tr.iters_per_chunk} iterations x "
                                             f"{n_envs} envs per call)")
        if stop["sig"] is not None:
            raise StartupInterrupted(stop["sig"])
    except KeyboardInterrupt as e:  # StartupInterrupted, or SIGINT's default where no handler is set
        end_session("interrupted", end_step=start_it * n_envs,
                    signal=signal.Signals(getattr(e, "signum", signal.SIGINT)).name)
        for s_, h in old.items():
            signal.signal(s_, h)
        for part in (logger, ckpt):
            if part:
                part.close()
        raise
    stop["training"] = True
    rows = []
    pace = float(os.environ.get("JAXSKILLS_PACE_S", "0") or 0)
    nan_ok = NOT_LOSSES + tuple(tr.objective.nan_metrics)

    def non_finite(what, first, last):
        good = f"newest checkpoint: env step {max(ckpt.steps()):,}" if ckpt and ckpt.steps() \
            else "no checkpoint was written yet"
        msg = (f"non-finite {what} in env steps {first * n_envs + 1:,}-{last * n_envs:,} "
               f"(interval ending at env step {last * n_envs:,}); stopped, {good}")
        end_session("non-finite", end_step=first * n_envs, error=msg)
        raise NonFiniteError(msg)

    try:
        prog.update(start_it * n_envs, {})
        if fill:  # env steps alone, until the buffer holds min_replay rows
            t0 = time.time()
            ts, ok = fill(ts)
            clock["train_seconds"] += time.time() - t0
            if not bool(jax.device_get(ok).all()):
                non_finite("observations or rewards", start_it, start_it + tr.fill_iters)
            start_it += tr.fill_iters
            prog.message(f"filled the buffer: {tr.fill_iters * n_envs:,} env steps in {time.time() - t0:.1f}s")
        # the intervals that reach total_steps (a fresh run: at least one past the fill)
        num_chunks = max(-(-(tr.total_iters - start_it) // tr.iters_per_chunk), int(not resume))
        end_it = start_it + num_chunks * tr.iters_per_chunk
        done = saved = 0  # intervals of this session
        for c in range(num_chunks):
            if stop["sig"] is not None or (stop_after_chunks is not None and c >= stop_after_chunks):
                break
            t0 = time.time()
            ts, m = chunk(ts)
            m, per_seed = _interval_metrics(jax.device_get(m), cfg.num_seeds, nan_ok)
            dt = time.time() - t0
            clock["train_seconds"] += dt
            first = start_it + c * tr.iters_per_chunk
            steps = (first + tr.iters_per_chunk) * n_envs
            if not m["finite"]:
                non_finite(", ".join(_non_finite(m, nan_ok)), first, first + tr.iters_per_chunk)
            row = {"env_steps": steps, **{k: (bool(v) if k == "finite" else float(v)) for k, v in m.items()},
                   "steps_per_sec": spc / dt, "updates_per_sec": m["updates"] / dt, "time": time.time()}
            row.update(per_seed)
            rows.append(row)
            if logger:
                logger.log(row)
            prog.update(steps, row)
            done = c + 1
            due = (every and done % every == 0) or \
                (checkpoint_minutes and time.time() - last_save[0] >= 60 * checkpoint_minutes)
            if ckpt and (done == num_chunks or due):
                last_save[0] = time.time()
                ckpt.save(steps, ts, cdict)
                clock["checkpoint_seconds"] += time.time() - last_save[0]
                saved = done
            if pace:  # JAXSKILLS_PACE_S: a pause per interval, so tests can signal mid-run
                time.sleep(pace)
        end_step = (start_it + done * tr.iters_per_chunk) * n_envs
        if done < num_chunks:
            if ckpt and saved < done:
                ckpt.save(end_step, ts, cdict)
                saved = done
            if stop["sig"] is not None:
                end_session("interrupted", end_step=end_step, signal=signal.Signals(stop["sig"]).name)
                raise Interrupted(stop["sig"], end_step, run_dir)
            end_session("stopped", end_step=end_step)
            prog.message(f"stopped at env step {end_step:,}; continue with --resume {run_dir}")
            return tr, ts, rows, None
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if logger:
            logger.close()
        if ckpt:
            ckpt.close()
    if not evaluate:
        end_session("finished", end_step=end_it * n_envs, evaluated=False)
        return tr, ts, rows, None
    ev = {**evaluate_seeds(tr, ts, position_metrics), "env_step": end_it * n_envs}  # the checkpoint it evaluates
    if run_dir:
        write_json(os.path.join(run_dir, "eval.json"), ev)  # atomic: the old one until this is complete
        end_session("finished", end_step=end_it * n_envs, eval_step=end_it * n_envs)
        prog.message(f"done: results in {run_dir} (config.json, metrics.jsonl, eval.json, tb/, checkpoints/)")
        stale = report_staleness(run_dir)
        if stale:  # a report of an earlier end of an extended run (said even with --quiet)
            print(stale, file=sys.stderr, flush=True)
    return tr, ts, rows, ev
