"""The command line walked systematically: every entry point x every kind of bad input
(unknown name, out-of-range number, wrong type, conflicting flags, resume mismatches, paths that
are not run dirs) exits 2 with one line on stderr, before anything compiles, and leaves every file
under the run dir and the given paths as it was.

The entry points run in this process as `python -m` runs them (`runpy`, `sys.argv`), against one
tiny VIC maze run trained once for the module; two cases also run as real subprocesses. Also here:
a SIGINT during compilation (the session is recorded as interrupted), the run dir on stdout, the
help texts, and the strict-JSON reader the other modules use.
"""
import hashlib
import json
import re
import os
import runpy
import shutil
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEPS = 128  # the module run: 2 logging intervals of 64 env steps


def strict_load(path):
    """json.load that refuses NaN / Infinity (as JavaScript's JSON.parse and other strict readers do)."""
    def refuse(name):
        raise ValueError(f"{path}: non-standard JSON constant {name}")

    with open(path, encoding="utf-8") as f:
        return json.loads(f.read(), parse_constant=refuse)


def assert_strict_json_tree(root):
    """Every *.json file under `root` parses with `strict_load`; returns their relative paths."""
    found = []
    for d, _, files in os.walk(root):
        if "checkpoints" in os.path.relpath(d, root).split(os.sep):
            continue  # orbax's own files
        for n in files:
            if n.endswith(".json"):
                strict_load(os.path.join(d, n))
                found.append(os.path.relpath(os.path.join(d, n), root))
    return sorted(found)


def snapshot(*paths):
    """{path: (size, mtime_ns, sha1)} of every file under `paths` (and which paths exist)."""
    out = {}
    for p in paths:
        out[p] = os.path.exists(p)
        for d, dirs, files in os.walk(p):
            for n in dirs + files:
                f = os.path.join(d, n)
                if os.path.isfile(f):
                    with open(f, "rb") as fh:
                        out[f] = (os.path.getsize(f), os.stat(f).st_mtime_ns, hashlib.sha1(fh.read()).hexdigest())
                else:
                    out[f] = "dir"
    return out


def run_module(module, argv, capsys):
    """`python -m module *argv` in this process -> (exit code, stdout, stderr)."""
    capsys.readouterr()
    old = sys.argv
    sys.argv = [module, *argv]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
        code = 0
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv = old
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def paths(tmp_path_factory):
    """A finished tiny VIC run on the bottleneck maze, an empty dir, a non-run dir with a file,
    and a path that does not exist."""
    from jaxskills.train.config import make_config
    from jaxskills.train.loop import train

    base = tmp_path_factory.mktemp("cli")
    run = str(base / "vic")
    cfg = make_config("demo", "maze_square_bottleneck", algo="vic", num_skills=3, num_envs=4, total_steps=STEPS,
                      log_every=64, hidden=(16,), disc_hidden=(16,), batch_size=16, min_replay=64,
                      buffer_size=256, option_length=10)
    train(cfg, run, quiet=True)
    import jaxskills.envs.brax_env  # noqa: F401 - brax's import-time prints ("Failed to import warp") here, not in a case
    from brax import envs  # noqa: F401
    empty = base / "empty"
    empty.mkdir()
    other = base / "other"
    other.mkdir()
    (other / "notes.txt").write_text("not a run")
    project = base / "project"  # a researcher's folder that happens to hold a run's config.json
    (project / "src").mkdir(parents=True)
    (project / "src" / "model.py").write_text("x = 1\n")
    (project / "data.csv").write_text("a,b\n1,2\n")
    shutil.copyfile(os.path.join(run, "config.json"), project / "config.json")
    foreign = base / "foreign"  # a config.json of some other tool
    foreign.mkdir()
    (foreign / "config.json").write_text('{"name": "my tool", "lr": 1}')
    return {"RUN": run, "EMPTY": str(empty), "OTHER": str(other), "MISSING": str(base / "missing"),
            "NEW": str(base / "new"), "OUT": str(base / "out"), "PROJECT": str(project), "FOREIGN": str(foreign)}


MAZE = ["--env", "maze_open", "--num-envs", "4", "--hidden", "16", "--disc-hidden", "16"]
# (entry point, argv with {RUN}/{EMPTY}/... placeholders, a piece of the expected one-line error)
CASES = [
    # unknown names
    ("experiments.run", [*MAZE, "--algo", "nope", "--run-dir", "{NEW}"], "--algo: unknown algorithm 'nope'"),
    ("experiments.run", ["--env", "nope", "--run-dir", "{NEW}"], "--env/--backend"),
    ("experiments.run", [*MAZE, "--preset", "nope", "--run-dir", "{NEW}"], "--preset"),
    ("experiments.run", ["--env", "halfcheetah", "--backend", "nope", "--run-dir", "{NEW}"], "--env/--backend"),
    ("experiments.run", [*MAZE, "--prior", "nope", "--run-dir", "{NEW}"], "--prior: unknown value 'nope'"),
    ("experiments.run", [*MAZE, "--no-such-flag", "--run-dir", "{NEW}"], "unrecognized arguments"),
    ("experiments.diayn_maze", ["--env", "maze_open", "--run-dir", "{NEW}"], "use python -m experiments.run"),
    ("jaxskills.report", ["{RUN}", "--untrained", "nope"], "invalid choice"),
    ("jaxskills.report", ["{RUN}", "--no-such-flag"], "unrecognized arguments"),
    # out-of-range numbers
    ("experiments.run", [*MAZE, "--num-envs", "0", "--run-dir", "{NEW}"], "--num-envs must be >= 1"),
    ("experiments.run", [*MAZE, "--gamma", "2", "--run-dir", "{NEW}"], "--gamma must be in (0, 1]"),
    ("experiments.run", [*MAZE, "--keep-checkpoints", "0", "--run-dir", "{NEW}"], "--keep-checkpoints must be >= 1"),
    ("experiments.diayn_maze", ["--num-skills", "1", "--run-dir", "{NEW}"], "--num-skills must be >= 2"),
    ("experiments.controller", ["--from", "{RUN}", "--env", "mountain_car", "--switch-every", "0",
                                "--run-dir", "{NEW}"], "--switch-every must be >= 1"),
    ("jaxskills.report", ["{RUN}", "--steps", "0"], "--steps must be >= 1"),
    ("jaxskills.report", ["{RUN}", "--seed-index", "1"], "--seed-index 1: this run trained one seed"),
    # wrong types
    ("experiments.run", [*MAZE, "--num-envs", "abc", "--run-dir", "{NEW}"], "invalid int value"),
    ("experiments.run", [*MAZE, "--hidden", "a,b", "--run-dir", "{NEW}"], "expected layer widths"),
    ("experiments.finetune", ["--from", "{RUN}", "--lr", "fast", "--run-dir", "{NEW}"], "invalid float value"),
    ("jaxskills.report", ["{RUN}", "--seed", "abc"], "invalid int value"),
    # conflicting flags
    ("experiments.run", [*MAZE, "--schedule", "interleave", "--run-dir", "{NEW}"], "--schedule interleave can't run here"),
    # retired flags name the one to use
    ("experiments.run", [*MAZE, "--overlap", "--run-dir", "{NEW}"], "--overlap is retired: use --schedule overlap"),
    ("experiments.vic_maze", ["--resume", "{RUN}", "--no-interleave"], "--no-interleave is retired: use --schedule"),
    ("experiments.run", [*MAZE, "--algo", "valor", "--duration", "fixed", "--run-dir", "{NEW}"],
     "--disc-input trajectory needs --duration episode"),
    ("experiments.run", ["--resume", "{RUN}", "--overwrite"], "--resume and --overwrite exclude each other"),
    ("experiments.run", ["--resume", "{RUN}", "--run-dir", "{NEW}"], "give either --run-dir or --resume"),
    ("experiments.finetune", ["--from", "{RUN}", "--resume", "{RUN}"], "give either --from RUN_DIR"),
    ("experiments.run", [*MAZE, "--run-dir", "{RUN}"], "exists: pass --resume"),
    ("experiments.finetune", ["--from", "{RUN}", "--env", "mountain_car", "--run-dir", "{RUN}"], "exists: pass --resume"),
    # resume mismatches
    ("experiments.run", ["--resume", "{RUN}", "--num-envs", "8"], "--num-envs: cannot be changed on --resume"),
    ("experiments.vic_maze", ["--resume", "{RUN}", "--total-steps", "64"], "the run is at env step"),
    ("experiments.vic_maze", ["--resume", "{RUN}", "--total-steps", "16"], "the run is at env step"),
    ("experiments.vic_maze", ["--resume", "{RUN}"], "the run finished at env step"),
    ("experiments.diayn_maze", ["--resume", "{RUN}"], "that run trains vic on maze_square_bottleneck"),
    ("experiments.diayn_maze", ["--resume", "{RUN}", "--total-steps", "256"], "that run trains vic"),
    ("experiments.finetune", ["--resume", "{RUN}"], "that run trains vic on maze_square_bottleneck, not a finetune run"),
    ("experiments.controller", ["--resume", "{RUN}"], "not a controller run"),
    ("experiments.finetune", ["--from", "{RUN}", "--env", "halfcheetah", "--run-dir", "{NEW}"],
     "--env halfcheetah: the skill run trained maze_square_bottleneck"),
    ("experiments.finetune", ["--from", "{RUN}", "--run-dir", "{NEW}"], "--env maze_square_bottleneck has no task reward"),
    ("experiments.controller", ["--from", "{RUN}", "--run-dir", "{NEW}"], "has no task reward"),
    ("experiments.run", ["--algo", "sac", "--env", "maze_open", "--skills-from", "{RUN}", "--run-dir", "{NEW}"],
     "has no task reward"),
    # paths that are not run dirs
    ("experiments.run", ["--resume", "{MISSING}"], "no config.json there (not a run dir)"),
    ("experiments.diayn_maze", ["--resume", "{EMPTY}"], "no config.json there (not a run dir)"),
    ("experiments.run", [*MAZE, "--run-dir", "{OTHER}", "--overwrite"], "does not look like a run dir"),
    ("experiments.run", [*MAZE, "--algo", "sac", "--skills-from", "{EMPTY}", "--run-dir", "{NEW}"],
     "--skills-from"),
    ("experiments.finetune", ["--run-dir", "{NEW}"], "--from RUN_DIR (a skill run) is required"),
    ("experiments.finetune", ["--from", "{OTHER}", "--run-dir", "{NEW}"], "--from"),
    ("experiments.controller", ["--from", "{MISSING}"], "--from"),
    ("jaxskills.report", ["{MISSING}"], "no config.json there (not a run dir)"),
    ("jaxskills.report", ["{EMPTY}"], "no config.json there (not a run dir)"),
    ("jaxskills.report", ["{EMPTY}", "--out", "{OUT}"], "no config.json there (not a run dir)"),
    ("jaxskills.report", ["{OTHER}", "--out", "{OUT}"], "no config.json there (not a run dir)"),
    ("jaxskills.report", ["{RUN}", "--out", "{OTHER}/notes.txt"], "a file, not a folder"),
    ("experiments.run", [*MAZE, "--run-dir", "{OTHER}/notes.txt"], "is a file, not a directory"),
    # --overwrite removes only a run dir's own files
    ("experiments.run", [*MAZE, "--run-dir", "{PROJECT}", "--overwrite"], "also holds data.csv, src/, which no run writes"),
    ("experiments.run", [*MAZE, "--run-dir", "{FOREIGN}", "--overwrite"], "does not look like a run dir"),
    # what needs a skill run or a task reward, a per-algorithm module's --algo, counts, memory
    ("experiments.run", ["--algo", "controller", "--env", "mountain_car", "--run-dir", "{NEW}"],
     "--algo controller needs --skills-from RUN_DIR"),
    ("experiments.run", [*MAZE, "--algo", "sac", "--run-dir", "{NEW}"], "--env maze_open has no task reward"),
    ("experiments.diayn_maze", ["--algo", "vic", "--run-dir", "{NEW}"],
     "--algo: python -m experiments.diayn_maze trains diayn"),
    ("experiments.vic_maze", ["--resume", "{RUN}", "--algo", "vic"], "--algo: python -m experiments.vic_maze trains vic"),
    ("experiments.run", [*MAZE, "--total-steps", "1.5", "--run-dir", "{NEW}"], "invalid int value: '1.5'"),
    ("experiments.run", [*MAZE, "--buffer-size", "1e-3", "--run-dir", "{NEW}"], "invalid int value: '1e-3'"),
    ("jaxskills.report", ["{RUN}", "--steps", "2.5"], "invalid int value: '2.5'"),
    ("experiments.run", [*MAZE, "--buffer-size", "1e11", "--run-dir", "{NEW}"],
     "--buffer-size 100,000,000,000: the training state needs"),
]


def _fill(argv, paths):
    return [a.format(**paths) for a in argv]


@pytest.mark.parametrize("module,argv,expect", CASES, ids=[f"{m.split('.')[-1]}:{' '.join(a)}" for m, a, _ in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(paths, capsys, module, argv, expect):
    argv = _fill(argv, paths)
    before = snapshot(*paths.values())
    t0 = time.time()
    code, out, err = run_module(module, argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), (code, err)
    assert expect in lines[0], lines[0]
    assert out == "", out
    assert snapshot(*paths.values()) == before, "a file changed"
    assert time.time() - t0 < 60  # refused before compiling anything


@pytest.mark.parametrize("module,argv", [("experiments.diayn_maze", ["--resume", "{RUN}"]),
                                         ("jaxskills.report", ["{EMPTY}", "--out", "{OUT}"])])
def test_bad_input_as_a_real_process(paths, module, argv):
    """The same in a fresh `python -m` process: exit code 2 and one line, warnings included."""
    before = snapshot(*paths.values())
    r = subprocess.run([sys.executable, "-m", module, *_fill(argv, paths)], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, env={**os.environ, "PYTHONPATH": ROOT})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and r.stdout == "", r.stderr
    assert snapshot(*paths.values()) == before


def test_counts_accept_scientific_notation():
    """Every count (a Config int, --checkpoint-every, the report's ints) takes 1e5; 1.5 does not."""
    import argparse

    from experiments.common import build_parser
    from jaxskills.analysis.report import build_parser as report_parser
    from jaxskills.train.config import Config, count

    a = build_parser(Config(), "").parse_args(["--total-steps", "1e5", "--buffer-size", "2.5e6",
                                               "--checkpoint-every", "1E3", "--num-envs", "64"])
    assert (a.total_steps, a.buffer_size, a.checkpoint_every, a.num_envs) == (100_000, 2_500_000, 1000, 64)
    assert report_parser().parse_args(["RUN", "--steps", "1e2", "--gif-frames", "2e1"]).steps == 100
    for bad in ("1.5", "1e-3", "nan", "inf", "1e", ""):
        with pytest.raises(argparse.ArgumentTypeError, match="invalid int value"):
            count(bad)


def _read_only(monkeypatch, *roots):
    """os.access as if everything under `roots` were on a read-only mount (chmod does not bind
    root, which the tests may run as; the code asks os.access before it writes)."""
    real = os.access

    def access(path, mode, **kw):
        p = os.path.abspath(path)
        if mode & os.W_OK and any(p == r or p.startswith(r + os.sep) for r in roots):
            return False
        return real(path, mode, **kw)

    monkeypatch.setattr(os, "access", access)


@pytest.mark.parametrize("module,argv,where", [
    ("experiments.vic_maze", ["--resume", "{RUN}", "--total-steps", "256"], "{RUN}"),
    ("experiments.run", [*MAZE, "--run-dir", "{OUT}/new"], "{OUT}"),
    ("experiments.run", [*MAZE, "--run-dir", "{EMPTY}"], "{EMPTY}"),
    ("jaxskills.report", ["{RUN}"], "{RUN}"),
])
def test_a_read_only_run_dir_or_folder_is_one_line(paths, capsys, monkeypatch, module, argv, where):
    where = where.format(**paths)
    os.makedirs(paths["OUT"], exist_ok=True)
    _read_only(monkeypatch, where)
    before = snapshot(*paths.values())
    code, out, err = run_module(module, _fill(argv, paths), capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and f"{where} is not writable" in lines[0], err
    assert snapshot(*paths.values()) == before


def test_a_write_refused_by_the_os_is_one_line(paths, capsys, monkeypatch):
    """Where the OS refuses a write that os.access allowed (a race, a full disk): one line naming
    the path, no traceback."""
    import jaxskills.train.loop as loop

    def refuse(path, *a, **k):
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(loop, "write_json", refuse)
    d = os.path.join(paths["OUT"], "refused")
    code, out, err = run_module("experiments.run", [*MAZE, "--run-dir", d], capsys)
    assert code == 2 and err.strip().splitlines() == [f"error: {os.path.join(d, 'config.json')}: Permission denied"], err


@pytest.mark.skipif(os.geteuid() == 0, reason="chmod does not bind root; the os.access tests above cover it")
def test_a_chmod_read_only_run_dir_is_one_line(paths, capsys, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(paths["RUN"], d)
    for root, dirs, files in os.walk(d):
        for n in dirs + files:
            os.chmod(os.path.join(root, n), 0o555 if n in dirs else 0o444)
    os.chmod(d, 0o555)
    try:
        code, _, err = run_module("experiments.vic_maze", ["--resume", str(d), "--total-steps", "256"], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1 and "is not writable" in err, err
        code, _, err = run_module("jaxskills.report", [str(d)], capsys)
        assert code == 2 and len(err.strip().splitlines()) == 1 and "is not writable" in err, err
    finally:
        for root, dirs, _ in os.walk(d):
            os.chmod(root, 0o755)


def test_overwrite_deletes_only_what_a_run_wrote(paths, tmp_path):
    """--overwrite of a run dir (with its report and a leftover .tmp) empties it; one thing more in it
    and nothing is deleted."""
    from jaxskills.train.errors import ConfigError
    from jaxskills.train.rundir import prepare_run_dir

    d = str(tmp_path / "run")
    shutil.copytree(paths["RUN"], d)
    for extra in ("summary.json", "report.html", "eval.json.tmp"):
        open(os.path.join(d, extra), "w").write("{}")
    os.makedirs(os.path.join(d, "report"))
    open(os.path.join(d, "thesis.tex"), "w").write("months of work")
    before = snapshot(d)
    with pytest.raises(ConfigError, match=r"also holds thesis.tex, which no run writes"):
        prepare_run_dir(d, resume=False, overwrite=True)
    assert snapshot(d) == before
    os.remove(os.path.join(d, "thesis.tex"))
    prepare_run_dir(d, resume=False, overwrite=True)
    assert os.listdir(d) == []


def test_the_module_run_writes_strict_json(paths):
    files = assert_strict_json_tree(paths["RUN"])
    assert {"config.json", "run_info.json", "eval.json"} <= set(files), files


def test_strict_json_helper_writes_null_for_non_finite(tmp_path):
    import numpy as np

    from jaxskills.jsonio import write_json

    p = write_json(str(tmp_path / "x.json"), {"a": float("nan"), "b": np.float32("inf"), "c": np.array([1.0, np.nan]),
                                              "d": (np.int64(3), True), 4: None})
    assert strict_load(p) == {"a": None, "b": None, "c": [1.0, None], "d": [3, True], "4": None}
    assert not os.path.exists(p + ".tmp")


def test_help_texts(paths, capsys):
    code, out, _ = run_module("experiments.run", ["--help"], capsys)
    assert code == 0 and all(a in " ".join(out.split()) for a in ("diayn |", "| vic", "| valor", "| proposal"))  # --algo lists its values
    code, out, _ = run_module("experiments.diayn_maze", ["--help"], capsys)
    assert code == 0 and "--algo" not in out  # a per-algorithm module: the algorithm is its own
    assert "--backend" not in out  # brax's pipeline: nothing to choose in the maze
    code, out, _ = run_module("experiments.controller", ["--help"], capsys)
    assert code == 0 and "every k steps to maximise the env's reward" in " ".join(out.split())  # not cut mid-sentence
    code, out, _ = run_module("experiments.finetune", ["--help"], capsys)
    assert "--env ENV             environment (default: the --from run's value)" in out
    code, out, _ = run_module("experiments.finetune", ["--from", paths["RUN"], "--help"], capsys)
    assert "(default: maze_square_bottleneck)" in out


def _wait_for(path, proc, timeout=120):
    t0 = time.time()
    while not os.path.exists(path):
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout
        time.sleep(0.01)


def test_sigint_during_compilation_is_recorded_as_interrupted_then_resume(tmp_path):
    """SIGINT before the first compiled call: exit 130, the session `interrupted` (also after a
    resume); the resume says what it continues, the rounding of --total-steps, and prints the run
    dir alone on stdout."""
    d = str(tmp_path / "run")
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(PYTHONPATH=ROOT, JAX_ENABLE_COMPILATION_CACHE="false")  # a real compile to interrupt
    cmd = [sys.executable, "-m", "experiments.diayn_maze", "--total-steps", "100", "--num-envs", "4",
           "--log-every", "64", "--hidden", "16", "--disc-hidden", "16", "--batch-size", "16", "--min-replay", "64",
           "--buffer-size", "256", "--num-skills", "3"]
    p = subprocess.Popen([*cmd, "--run-dir", d], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    _wait_for(os.path.join(d, "run_info.json"), p)  # written just before the compile
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 130, err
    assert "stopped by SIGINT before training started" in err and out == ""
    s = strict_load(os.path.join(d, "run_info.json"))["sessions"]
    assert [x["status"] for x in s] == ["interrupted"] and s[0]["signal"] == "SIGINT", s
    r = subprocess.run([sys.executable, "-m", "experiments.diayn_maze", "--resume", d], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout == d + "\n"  # RUN=$(python -m experiments.diayn_maze ...) works
    assert "(diayn on maze_square_bottleneck)" in r.stderr
    assert re.search(r"--total-steps 100 rounded up to \d+", r.stderr), r.stderr
    s = strict_load(os.path.join(d, "run_info.json"))["sessions"]
    assert [x["status"] for x in s] == ["interrupted", "finished"], s
