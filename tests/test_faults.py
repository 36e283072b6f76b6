"""Fault injection over a finished run dir: each file the project writes is corrupted
in turn (config.json, run_info.json, a middle and the last line of metrics.jsonl, eval.json,
the checkpoints' files, summary.json), then the run is resumed and reported. Each case ends in
one line on stderr or a correct result, and every file that held valid data is unchanged
(hashes compared). Also here: extending a finished run keeps its eval.json until the new one
replaces it, the report is marked stale once a newer checkpoint exists, and the report with
--out works without writing to the run dir.

One tiny DIAYN maze run (3 logging intervals, a checkpoint each) and its report are made once
for the module; the resumes and reports run in this process and hit the persistent compilation
cache (min compile time 0 here), so each case costs seconds."""
import hashlib
import json
import os
import shutil

import jax
import pytest

from tests.test_cli import run_module

FAST = ["--escape-steps", "5", "--escape-random", "1", "--untrained-steps", "5", "--untrained-episodes", "2",
        "--untrained", "random", "--no-frames", "--no-escape-skills", "--steps", "10", "--quiet"]
ROWS = [120, 184, 248]  # the fill-up (56 env steps), then 3 intervals of 64: a row and a checkpoint each
EXTEND = ["--total-steps", "312", "--quiet"]  # one interval more


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    from jaxskills.analysis.report import make_report
    from jaxskills.train.config import make_config
    from jaxskills.train.loop import train

    old = {k: getattr(jax.config, k) for k in ("jax_persistent_cache_min_compile_time_secs",
                                           "jax_persistent_cache_min_entry_size_bytes")}
    for k in old:  # every program cached: the cases' resumes and reports compile the same ones
        jax.config.update(k, 0)
    d = str(tmp_path_factory.mktemp("faults") / "run")
    cfg = make_config("demo", "maze_square_bottleneck", num_skills=3, num_envs=8, total_steps=248, log_every=64,
                      hidden=(16,), disc_hidden=(16,), episode_length=30, batch_size=16, min_replay=64,
                      buffer_size=512)
    train(cfg, d, quiet=True)
    assert [r["env_steps"] for r in _rows(d)] == ROWS
    _report(d)
    yield d
    for k, v in old.items():
        jax.config.update(k, v)


def _report(d, *extra):
    from jaxskills.analysis.report import main

    return main([d, *FAST, *extra])


def _rows(d):
    with open(os.path.join(d, "metrics.jsonl")) as f:
        return [json.loads(l) for l in f if l.strip()]


def hashes(d):
    out = {}
    for root, _, files in os.walk(d):
        for n in files:
            p = os.path.join(root, n)
            with open(p, "rb") as f:
                out[os.path.relpath(p, d)] = hashlib.sha1(f.read()).hexdigest()
    return out


REPORT_FILES = ("summary.json", "report.html", "report" + os.sep)  # what a report rewrites


def unchanged(before, d, but=()):
    """Every file of `before` still there with the same hash, except those under `but`."""
    after = hashes(d)
    changed = [f for f, h in before.items() if not f.startswith(tuple(but)) and after.get(f) != h]
    assert not changed, changed


def one_line(err, *parts):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and all(p in lines[0] for p in parts), err


def _copy(finished, tmp_path):
    d = str(tmp_path / "run")
    shutil.copytree(finished, d)
    return d


def _ckpt_files(d, step):
    sd = os.path.join(d, "checkpoints", str(step))
    return sorted(os.path.relpath(os.path.join(r, f), d) for r, _, fs in os.walk(sd) for f in fs)


def _flip(path, at=None):
    """Change one byte of `path` (its middle, or `at`) and return what it was."""
    with open(path, "r+b") as f:
        data = bytearray(f.read())
        i = len(data) // 2 if at is None else at
        data[i] ^= 0xFF
        f.seek(0)
        f.write(data)


# --- files that a resume refuses: one line, nothing changed ------------------------------------------------
@pytest.mark.parametrize("name,text,expect", [
    ("config.json", "{garbage", "config.json: not a readable run config"),
    ("config.json", '{"algo": "diayn", "num_envs": "eight"}', "--num-envs must be an integer"),
    ("run_info.json", "[1, 2", "run_info.json: not a run's record"),
])
def test_a_corrupt_config_or_run_info_is_one_line_and_changes_nothing(finished, tmp_path, capsys, name, text, expect):
    d = _copy(finished, tmp_path)
    with open(os.path.join(d, name), "w") as f:
        f.write(text)
    before = hashes(d)
    code, out, err = run_module("experiments.run", ["--resume", d, *EXTEND], capsys)
    assert code == 2, err
    one_line(err, name, expect)
    unchanged(before, d)
    if name == "config.json":  # the report reads it too; run_info.json is no input of the report
        assert _report(d) == 2
        one_line(capsys.readouterr().err, name)
        unchanged(before, d)


@pytest.mark.parametrize("where", ["middle", "last"])
def test_a_bad_metrics_line_with_rows_after_it_is_one_line_and_nothing_is_rewritten(finished, tmp_path, capsys, where):
    """A line that is not a row: the resume names the file and line and rewrites nothing (metrics.jsonl,
    tb/); the report leaves the line out of its curves and says so. A complete last line (it ends in a
    newline: no kill cut it) is such a line too."""
    d = _copy(finished, tmp_path)
    path = os.path.join(d, "metrics.jsonl")
    lines = open(path).read().splitlines(keepends=True)
    n = 2 if where == "middle" else len(lines)
    lines[n - 1] = "{garbage\n"
    open(path, "w").writelines(lines)
    before = hashes(d)
    code, out, err = run_module("experiments.run", ["--resume", d, *EXTEND], capsys)
    assert code == 2, err
    one_line(err, f"metrics.jsonl line {n}: not a metrics row",
             "rows follow it" if where == "middle" else "it ends in a newline (no kill cut it short)")
    unchanged(before, d)
    if where == "middle":
        assert _report(d) == 0
        s = json.load(open(os.path.join(d, "summary.json")))
        assert any(f"metrics.jsonl line(s) {n}: not rows" in x for x in s["notes"]), s["notes"]
        unchanged(before, d, but=REPORT_FILES)


def test_a_torn_last_metrics_line_is_dropped_with_a_message(finished, tmp_path, capsys):
    """A last line cut short by a kill (no newline at its end) is the only line a resume drops; it
    says so, and every row before it is kept as it was."""
    d = _copy(finished, tmp_path)
    path = os.path.join(d, "metrics.jsonl")
    text = open(path).read()
    cut = text.rindex("\n", 0, len(text) - 1) + 1 + 30  # 30 characters into the last row
    open(path, "w").write(text[:cut])
    kept = text[:text.rindex("\n", 0, len(text) - 1) + 1]
    code, out, err = run_module("experiments.run", ["--resume", d, "--total-steps", "312"], capsys)
    assert code == 0, err
    assert f"metrics.jsonl line {len(ROWS)}: a row cut short by a kill; dropped" in err
    assert open(path).read().startswith(kept)
    assert [r["env_steps"] for r in _rows(d)] == ROWS[:-1] + [312]


def test_a_corrupt_eval_json_is_evaluated_again(finished, tmp_path, capsys):
    """eval.json that does not parse: the finished run is evaluated again on --resume (the same
    bytes: evaluation is deterministic), nothing else changes; the report reads it as absent."""
    d = _copy(finished, tmp_path)
    good = open(os.path.join(d, "eval.json"), "rb").read()
    open(os.path.join(d, "eval.json"), "w").write('{"return": [1')
    assert _report(d) == 0
    before = hashes(d)
    code, out, err = run_module("experiments.run", ["--resume", d, "--quiet"], capsys)
    assert code == 0, err
    assert open(os.path.join(d, "eval.json"), "rb").read() == good
    unchanged(before, d, but=("eval.json", "run_info.json", "tb" + os.sep, "metrics.jsonl", "config.json"))
    assert [r["env_steps"] for r in _rows(d)] == ROWS


def test_a_corrupt_summary_json_is_stale_and_rewritten(finished, tmp_path, capsys):
    from jaxskills.train.rundir import report_staleness

    d = _copy(finished, tmp_path)
    assert report_staleness(d) is None
    open(os.path.join(d, "summary.json"), "w").write("{")
    assert "summary.json: unreadable" in report_staleness(d)
    before = hashes(d)
    code, out, err = run_module("experiments.run", ["--resume", d], capsys)  # finished: nothing to do
    assert code == 2
    one_line(err, "the run finished at env step 248")
    unchanged(before, d)
    assert _report(d) == 0
    assert report_staleness(d) is None
    unchanged(before, d, but=REPORT_FILES)


# --- checkpoints ---------------------------------------------------------------------------------------------
def test_every_file_of_every_checkpoint_is_verified(finished, tmp_path):
    """A changed byte in any file of any checkpoint (its manifest included) makes that checkpoint
    unusable before orbax reads it."""
    from jaxskills.train.checkpoint import verify_manifest

    d = _copy(finished, tmp_path)
    for step in ROWS:
        sd = os.path.join(d, "checkpoints", str(step))
        for rel in _ckpt_files(d, step):
            p = os.path.join(d, rel)
            if os.path.getsize(p) == 0:
                continue
            good = open(p, "rb").read()
            _flip(p)
            with pytest.raises(ValueError):
                verify_manifest(sd)
            open(p, "wb").write(good)
        verify_manifest(sd)


def test_a_corrupt_newest_checkpoint_falls_back_and_keeps_it(finished, tmp_path, capsys):
    """The report uses the previous checkpoint (and says so); the resume too, moving the bad one
    aside unchanged, keeping every row up to the checkpoint it resumed from and redoing the rest
    to the same numbers."""
    from jaxskills.train.logging import TIMING_KEYS

    d = _copy(finished, tmp_path)
    files = [f for f in _ckpt_files(d, ROWS[-1]) if os.sep + "d" + os.sep in f]
    big = max(files, key=lambda f: os.path.getsize(os.path.join(d, f)))
    _flip(os.path.join(d, big))
    bad = {f: h for f, h in hashes(d).items() if f.startswith(os.path.join("checkpoints", str(ROWS[-1])))}
    assert _report(d) == 0
    s = json.load(open(os.path.join(d, "summary.json")))
    assert s["checkpoint_step"] == ROWS[-2] and any("is unusable" in n for n in s["notes"]), s["notes"]
    assert any("eval.json evaluates the checkpoint at env step 248" in n for n in s["notes"])
    before = hashes(d)
    rows = _rows(d)
    code, out, err = run_module("experiments.run", ["--resume", d], capsys)  # finished: refused, in one line
    assert code == 2
    one_line(err, "the run finished at env step 248")
    unchanged(before, d)
    code, out, err = run_module("experiments.run", ["--resume", d, *EXTEND], capsys)
    assert code == 0, err
    assert "using the previous good checkpoint, step 184" in err
    moved = {f.replace("checkpoints_unusable", "checkpoints", 1): h for f, h in hashes(d).items()
             if f.startswith("checkpoints_unusable")}
    assert moved == bad  # moved aside as it was
    strip = lambda rs: [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in rs]  # noqa: E731
    assert _rows(d)[:2] == rows[:2] and strip(_rows(d))[:3] == strip(rows)  # 248 redone to the same numbers
    assert [r["env_steps"] for r in _rows(d)] == ROWS + [312]
    unchanged(before, d, but=("eval.json", "run_info.json", "tb" + os.sep, "metrics.jsonl", "config.json",
                              os.path.join("checkpoints", str(ROWS[-1])),  # moved aside (above)
                              os.path.join("checkpoints", str(ROWS[0]))))  # rotated out: --keep-checkpoints 3


def test_no_usable_checkpoint_is_one_line_and_changes_nothing(finished, tmp_path, capsys):
    d = _copy(finished, tmp_path)
    for step in ROWS:
        _flip(os.path.join(d, "checkpoints", str(step), "jaxskills_files.json"), at=0)  # the manifest itself
    before = hashes(d)
    code, out, err = run_module("experiments.run", ["--resume", d, *EXTEND], capsys)
    assert code == 3 and "none of the checkpoints [120, 184, 248] is usable" in err.strip().splitlines()[-1], err
    unchanged(before, d)
    assert _report(d) == 2
    one_line(capsys.readouterr().err, "no usable checkpoint")
    unchanged(before, d)


# --- extending a finished run; the report's staleness; a read-only run dir -----------------------------------
def test_extending_keeps_eval_json_until_replaced_and_marks_the_report_stale(finished, tmp_path, capsys):
    from jaxskills.train.rundir import report_staleness
    from jaxskills.train.loop import train
    from jaxskills.train.rundir import check_resume, eval_step, load_config
    import dataclasses

    d = _copy(finished, tmp_path)
    good = open(os.path.join(d, "eval.json"), "rb").read()
    cfg = dataclasses.replace(load_config(d), total_steps=376)  # two intervals more
    train(cfg, d, resume=True, quiet=True, stop_after_chunks=1)  # as if killed after one
    assert open(os.path.join(d, "eval.json"), "rb").read() == good  # the finished run's results are kept
    assert eval_step(d) == 248
    assert "stale: the report describes the checkpoint at env step 248, the run's newest is at 312" \
        in report_staleness(d)
    check_resume(d, cfg)  # not "finished": eval.json evaluates an older checkpoint
    code, out, err = run_module("experiments.run", ["--resume", d, "--quiet"], capsys)
    assert code == 0, err
    assert "stale" in err  # the finished extension says its report is of the earlier end
    ev = json.load(open(os.path.join(d, "eval.json")))
    assert ev["env_step"] == 376 == eval_step(d)
    assert json.load(open(os.path.join(d, "run_info.json")))["sessions"][-1]["eval_step"] == 376


def test_a_signal_during_the_final_evaluation_lets_it_finish(finished, tmp_path, monkeypatch, capsys):
    """SIGINT while the last interval's checkpoint is evaluated: eval.json is still written and the
    session ends "finished" (the handler takes the signal; no KeyboardInterrupt cuts it short)."""
    import signal
    from jaxskills.train import loop
    from jaxskills.train.rundir import load_config

    d = _copy(finished, tmp_path)
    os.remove(os.path.join(d, "eval.json"))  # trained to the end, not evaluated: --resume evaluates it
    real = loop.evaluate_seeds

    def signalled(*a, **kw):
        os.kill(os.getpid(), signal.SIGINT)  # handled at the next bytecode, inside the evaluation
        return real(*a, **kw)

    monkeypatch.setattr(loop, "evaluate_seeds", signalled)
    loop.train(load_config(d), d, resume=True)
    ev = json.load(open(os.path.join(d, "eval.json")))
    assert ev["env_step"] == ROWS[-1]
    assert json.load(open(os.path.join(d, "run_info.json")))["sessions"][-1]["status"] == "finished"
    assert "got SIGINT: every env step is trained; letting the evaluation finish" in capsys.readouterr().err


def test_report_with_out_writes_nothing_in_a_read_only_run_dir(finished, tmp_path, monkeypatch):
    from tests.test_cli import _read_only

    d = _copy(finished, tmp_path)
    out = str(tmp_path / "elsewhere")
    before = hashes(d)
    names = sorted(os.listdir(d))
    _read_only(monkeypatch, d)
    assert _report(d, "--out", out) == 0
    assert hashes(d) == before and sorted(os.listdir(d)) == names  # not even a .tmp
    s = json.load(open(os.path.join(out, "summary.json")))
    assert os.path.exists(os.path.join(out, "report.html"))
    assert all(os.path.exists(os.path.join(out, f)) for f in s["files"].values())
    from jaxskills.train.rundir import report_staleness

    assert report_staleness(d, out) is None
