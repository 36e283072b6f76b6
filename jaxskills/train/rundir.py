"""A run dir on disk: what it holds, whether it may be used, and one reader of each of its files.

    config.json      the full Config (what --resume reads)
    run_info.json    config, and per session: versions, git commit, argv, start/end step, status,
                     what auto settings resolved to (schedule, end_buffer_rows)
    metrics.jsonl    one row per logging interval      tb/   the same scalars for TensorBoard
    checkpoints/     orbax, one dir per env step, last K kept
    eval.json        deterministic evaluation at the end

The loop, the report, `jaxskills.compare` and the study read a run through these functions only.
Resume rules: docs/RUNS.md.
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess

from jaxskills.jsonio import read_json
from jaxskills.train.config import Config, _validate_types, planned_steps
from jaxskills.train.errors import ConfigError
from jaxskills.train.migrate import migrate_run_dir

# what a run dir may hold, all written by this project: --overwrite deletes these and nothing else
RUN_FILES = ("config.json", "run_info.json", "metrics.jsonl", "eval.json", "summary.json", "report.html",
             "finetune.json", "comparison.json", "comparison.png")
RUN_DIRS = ("tb", "checkpoints", "checkpoints_unusable", "report")
RUN_SUBRUNS = ("baseline",)  # a finetune run's SAC from scratch: a run dir of its own


def _short(e: Exception) -> str:
    s = str(e).strip()
    return (s.splitlines()[0] if s else type(e).__name__)[:160]


# --- config.json and run_info.json ---------------------------------------------------------------
def reading_config(cfg: Config) -> Config:
    """cfg for reading a run's checkpoint and rolling its skills out on this machine: one device.
    A run trained over several (--devices, e.g. on a multi-GPU host) has the same state shapes,
    and is read where there are fewer (its report on a CPU)."""
    return dataclasses.replace(cfg, devices=1)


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
    d.setdefault("flat_params", False)  # a config.json without the field: per-leaf parameters
    cfg = Config(**d)
    errs = []
    _validate_types(cfg, lambda ok, msg: ok or errs.append(msg))
    if errs:
        raise ConfigError(f"{path}: not a run config ({errs[0]})")
    return cfg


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


def sessions(run_dir: str) -> list:
    """The sessions run_info.json records ([]: none, or no readable record), each a dict."""
    info = read_json(os.path.join(run_dir, "run_info.json"))
    got = info.get("sessions") if isinstance(info, dict) else None
    return [s for s in got if isinstance(s, dict)] if isinstance(got, list) else []


def commits(run_dir: str) -> list:
    """The git commits (short, "?" where unknown) the run's sessions trained on, sorted."""
    return sorted({(s.get("git_commit") or "?")[:7] for s in sessions(run_dir)})


# names the commit of the code where git cannot: a copy of the tree run on another machine (the
# device tool's) carries a .git that need not be the tree's
COMMIT_ENV = "JAXSKILLS_COMMIT"


def _given_commit() -> str:
    return os.environ.get(COMMIT_ENV, "").strip()


def code_commit(short: bool = False) -> str | None:
    """The git commit of the code running now (None: not a git checkout); $JAXSKILLS_COMMIT where set."""
    given = _given_commit()
    if given:
        return given[:7] if short else given
    return _git("rev-parse", *(["--short"] if short else []), "HEAD")


def code_dirty() -> bool | None:
    """Whether tracked files differ from `code_commit()` (None: not a git checkout, or the commit
    given by $JAXSKILLS_COMMIT, which this copy's git cannot compare with)."""
    if _given_commit():
        return None
    return None if code_commit() is None else bool(_git("status", "--porcelain", "--untracked-files=no"))


def _git(*args):
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        r = subprocess.run(["git", "-C", here, *args], capture_output=True, text=True, timeout=5)
        return r.stdout.strip() if r.returncode == 0 else None
    except Exception:  # noqa: BLE001
        return None


# --- metrics.jsonl ---------------------------------------------------------------------------------
class MetricsFileError(ValueError):
    """A line of metrics.jsonl that is not a row, other than a torn last line (one line)."""


def parse_metrics(path: str, strict: bool = True):
    """(rows, torn, bad) of a metrics.jsonl. torn: the line number of a last line that a kill cut
    short (no newline at its end, not JSON): left out. Any other line that is not a JSON object
    with env_steps (a hand edit, a disk fault) raises MetricsFileError naming the file and the
    line; strict=False leaves it out instead and lists its number in `bad`. Blank lines are
    skipped. A missing file: no rows."""
    rows, torn, bad = [], None, []
    if not os.path.exists(path):
        return rows, torn, bad
    with open(path, encoding="utf-8", errors="replace") as f:
        lines = f.read().split("\n")
    last = len(lines) - 1  # lines[last] is "" when the file ends with a newline
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            ok = isinstance(row, dict) and isinstance(row.get("env_steps"), int)
        except ValueError:
            row, ok = None, False
        if ok:
            rows.append(row)
        elif i == last and row is None:  # cut short by a kill: the row after the newest checkpoint
            torn = i + 1
        elif strict:
            why = ("rows follow it" if any(x.strip() for x in lines[i + 1:])
                   else "it ends in a newline (no kill cut it short)")
            raise MetricsFileError(f"{path} line {i + 1}: not a metrics row ({line[:40]!r}) and {why}; "
                                   f"nothing was changed: repair or remove that line")
        else:
            bad.append(i + 1)
    return rows, torn, bad


def read_metrics(run_dir: str, bad: list | None = None) -> list:
    """The rows of run_dir/metrics.jsonl ([]: no file); lines that are not rows (one cut by a
    kill, a hand edit) are left out, and their numbers appended to `bad` where given."""
    rows, torn, lines = parse_metrics(os.path.join(run_dir, "metrics.jsonl"), strict=False)
    if bad is not None:
        bad += lines + ([torn] if torn else [])
    return rows


def last_row(run_dir: str) -> dict:
    """The newest row of metrics.jsonl ({}: none yet)."""
    rows = read_metrics(run_dir)
    return rows[-1] if rows else {}


def last_step(run_dir: str) -> int:
    """The highest env step metrics.jsonl has a row for (0: none yet)."""
    return max((r["env_steps"] for r in read_metrics(run_dir)), default=0)


# --- checkpoints/, eval.json and the report --------------------------------------------------------
def newest_checkpoint_step(run_dir: str) -> int | None:
    """Env step of the newest checkpoint directory in run_dir/checkpoints (None: none yet)."""
    d = os.path.join(run_dir, "checkpoints")
    steps = [int(n) for n in os.listdir(d) if n.isdigit()] if os.path.isdir(d) else []
    return max(steps) if steps else None


def eval_step(run_dir: str) -> int | None:
    """The env step whose state run_dir/eval.json evaluates (its own `env_step`; for runs whose
    eval.json has no such key, the end step of the last session that finished with an
    evaluation), or None: no readable eval.json."""
    ev = read_json(os.path.join(run_dir, "eval.json"))
    if not isinstance(ev, dict):
        return None
    if isinstance(ev.get("env_step"), int):
        return ev["env_step"]
    for s in reversed(sessions(run_dir)):
        if s.get("status") == "finished" and s.get("evaluated", True):
            return s.get("end_step")
    return None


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


# --- may the run dir be used? ------------------------------------------------------------------------
def require_run_dir(path: str, flag: str) -> None:
    """One-line ConfigError naming `flag` unless `path` holds a run's config.json."""
    if not os.path.exists(os.path.join(path, "config.json")):
        raise ConfigError(f"{flag} {path}: no config.json there (not a run dir)")


def not_writable(path: str) -> str | None:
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
    bad = not_writable(run_dir)
    for n in files:
        f = os.path.join(run_dir, n)
        if bad is None and os.path.exists(f) and not os.access(f, os.W_OK):
            bad = f
    if bad:
        raise ConfigError(f"{what} {run_dir}: {bad} is not writable (read-only or no permission)")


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
