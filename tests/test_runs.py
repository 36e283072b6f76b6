"""Runs a researcher can trust: exact resume after SIGKILL/SIGTERM, corrupt checkpoints,
NaN guard, run-dir refusal, TensorBoard = metrics.jsonl, validation and --help.

The CLI tests run `python -m experiments.common` on point_maze with tiny nets (a fill-up of
56 env steps, then 5 logging intervals of 480), sharing one persistent JAX compilation cache so that only the
first run and the NaN run compile.
"""
import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskills.train.checkpoint import Checkpointer
from jaxskills.train.logging import TIMING_KEYS, read_tensorboard
from jaxskills.train.rundir import read_metrics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--env", "point_maze", "--total-steps", "2400", "--num-envs", "8", "--log-every", "480",
        "--hidden", "16", "--disc-hidden", "16", "--episode-length", "50", "--batch-size", "16",
        "--min-replay", "64", "--buffer-size", "1000", "--num-skills", "4", "--utd", "0.125",
        "--eval-episodes", "1"]
N_CHUNKS = 5
FILL = 56  # env steps before the first interval: the buffer's fill-up to --min-replay 64 (7 iterations)
STEPS = [FILL + 480 * (i + 1) for i in range(N_CHUNKS)]  # the logged intervals' ends


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    e = dict(os.environ, PYTHONPATH=ROOT, JAX_COMPILATION_CACHE_DIR=str(tmp_path_factory.mktemp("jaxcache")),
             JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0", JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0")
    return e


def cli(env, *args, module="experiments.common", wait=True):
    cmd = [sys.executable, "-m", module, *args]
    if not wait:
        return subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)


def results(run_dir):
    """What must be identical between runs: metrics rows without wall-clock columns, eval.json."""
    rows = [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in read_metrics(run_dir)]
    with open(os.path.join(run_dir, "eval.json")) as f:
        return rows, json.load(f)


def newest_step(run_dir):
    return max(int(n) for n in os.listdir(os.path.join(run_dir, "checkpoints")) if n.isdigit())


def wait_rows(proc, run_dir, n, timeout=120):
    path = os.path.join(run_dir, "metrics.jsonl")
    t0 = time.time()
    while time.time() - t0 < timeout:
        assert proc.poll() is None, proc.communicate()
        if os.path.exists(path):
            with open(path) as f:
                if sum(1 for l in f if l.endswith("\n")) >= n:
                    return
        time.sleep(0.02)
    raise TimeoutError


@pytest.fixture(scope="module")
def reference(env, tmp_path_factory):
    d = str(tmp_path_factory.mktemp("ref") / "run")
    r = cli(env, *TINY, "--run-dir", d, "--quiet")
    assert r.returncode == 0, r.stderr
    return d


def test_reference_run_layout(reference):
    rows, ev = results(reference)
    assert [r["env_steps"] for r in rows] == STEPS
    assert all(r["finite"] for r in rows)
    info = json.load(open(os.path.join(reference, "run_info.json")))
    s = info["sessions"][-1]
    assert info["config"]["env"] == "point_maze" and s["status"] == "finished" and s["end_step"] == 2456
    assert s["versions"]["jax"] == jax.__version__ and "git_commit" in s
    from jaxskills.xla import GPU_DEFAULTS  # the run's XLA flags, with the GPU defaults its command line added
    assert all(f in s["xla_flags"].split() for f in GPU_DEFAULTS)
    assert s["schedule"] == "serial"  # what --schedule resolved to
    assert s["end_buffer_rows"] == 0  # what --end-buffer-size 0 (auto) resolved to: DIAYN keeps none
    assert sorted(int(n) for n in os.listdir(os.path.join(reference, "checkpoints"))) == STEPS[-3:]
    assert "return" in ev and "compile_seconds" not in ev
    # the session's clock: training calls and checkpoint saves apart from compiling
    assert 0 < s["train_seconds"] < (time.time() - os.path.getmtime(os.path.join(reference, "config.json"))) + 1
    assert s["checkpoint_seconds"] > 0 and s["compile_seconds"] > 0


def test_sigkill_at_random_moment_then_resume_is_exact(env, reference, tmp_path):
    rng = random.Random()
    k, delay = rng.randint(1, N_CHUNKS - 2), rng.uniform(0, 0.15)
    d = str(tmp_path / "run")
    paced = {**env, "JAXSKILLS_PACE_S": "0.1"}  # so that it can't finish before the kill
    p = cli(paced, *TINY, "--run-dir", d, "--quiet", wait=False)
    wait_rows(p, d, k)
    time.sleep(delay)
    p.kill()
    p.communicate()
    assert p.returncode == -signal.SIGKILL
    r = cli(env, "--resume", d, "--quiet")
    assert r.returncode == 0, (k, delay, r.stderr)
    assert results(d) == results(reference), f"killed after {k} intervals + {delay:.2f}s"
    statuses = [s["status"] for s in json.load(open(os.path.join(d, "run_info.json")))["sessions"]]
    assert statuses == ["running", "finished"]  # the killed session never got to say more
    tb = read_tensorboard(os.path.join(d, "tb"))  # rebuilt on resume: one value per interval
    assert [s for s, _ in tb["disc_loss"]] == STEPS


def test_sigterm_writes_checkpoint_and_resume_continues(env, reference, tmp_path):
    d = str(tmp_path / "run")
    paced = {**env, "JAXSKILLS_PACE_S": "0.25"}  # a fast CPU would finish before the signal lands
    p = cli(paced, *TINY, "--run-dir", d, "--checkpoint-every", "0", wait=False)  # no periodic ones
    wait_rows(p, d, 2)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 128 + signal.SIGTERM, err
    last = read_metrics(d)[-1]["env_steps"]
    assert os.listdir(os.path.join(d, "checkpoints")) == [str(last)] and last < 2456
    assert f"stopped by SIGTERM at env step {last:,} (checkpoint written); resume with: python -m experiments.common --resume {d}" in err
    assert json.load(open(os.path.join(d, "run_info.json")))["sessions"][-1]["status"] == "interrupted"
    r = cli(env, "--resume", d, "--quiet")
    assert r.returncode == 0, r.stderr
    assert results(d) == results(reference)


def test_truncated_newest_checkpoint_falls_back_to_previous(env, reference, tmp_path):
    d = str(tmp_path / "run")
    shutil.copytree(reference, d)
    os.remove(os.path.join(d, "eval.json"))
    step_dir = os.path.join(d, "checkpoints", "2456")
    files = [os.path.join(r, f) for r, _, fs in os.walk(step_dir) for f in fs if f != "jaxskills_files.json"]
    big = max(files, key=os.path.getsize)
    with open(big, "r+b") as f:
        f.truncate(os.path.getsize(big) // 2)
    partial = os.path.join(d, "checkpoints", "2880.orbax-checkpoint-tmp-1234")  # a save cut short
    shutil.copytree(os.path.join(d, "checkpoints", "1976"), partial)
    r = cli(env, "--resume", d, "--quiet")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    assert any("checkpoint" in l and "2456 is unusable" in l and "truncated" in l for l in lines), r.stderr
    assert any("previous good checkpoint, step 1,976" in l for l in lines), r.stderr
    assert any("removed 2880.orbax-checkpoint-tmp-1234" in l for l in lines), r.stderr
    assert not os.path.exists(partial)
    assert os.path.getsize(os.path.join(d, "checkpoints_unusable", "2456", os.path.relpath(big, step_dir))) \
        == os.path.getsize(big.replace(d, reference)) // 2  # kept as it was, not overwritten
    assert results(d) == results(reference)  # the last interval was redone, identically


def test_a_run_written_with_retired_fields_resumes_after_a_one_time_migration(env, reference, tmp_path):
    """A run whose config.json and checkpoint metadata hold the retired overlap / interleave and
    sac_pass fields: --resume migrates config.json (noted in run_info.json), restores the
    checkpoint through the same mapping and trains the numbers of the uninterrupted run."""
    from jaxskills.train.checkpoint import write_manifest

    def old_style(cfg):
        cfg = {k: v for k, v in cfg.items() if k != "schedule"}
        return {**cfg, "overlap": False, "interleave": False, "sac_pass": "auto"}

    d = str(tmp_path / "run")
    shutil.copytree(reference, d)
    os.remove(os.path.join(d, "eval.json"))
    shutil.rmtree(os.path.join(d, "checkpoints", str(STEPS[-1])))  # resume from the one before
    cfg_path = os.path.join(d, "config.json")
    new = json.load(open(cfg_path))
    json.dump(old_style(new), open(cfg_path, "w"))
    for step in os.listdir(os.path.join(d, "checkpoints")):
        meta_path = os.path.join(d, "checkpoints", step, "meta", "metadata")
        meta = json.load(open(meta_path))
        json.dump({**meta, "config": old_style(meta["config"])}, open(meta_path, "w"))
        write_manifest(os.path.join(d, "checkpoints", step))
    r = cli(env, "--resume", d, "--quiet")
    assert r.returncode == 0, r.stderr
    assert json.load(open(cfg_path)) == new
    info = json.load(open(os.path.join(d, "run_info.json")))
    assert len(info["config_migrated"]["changes"]) == 2
    assert info["sessions"][-1]["start_step"] == STEPS[-2] and info["sessions"][-1]["status"] == "finished"
    assert not os.path.exists(os.path.join(d, "checkpoints_unusable"))  # every checkpoint matched
    assert results(d) == results(reference)


def test_nan_stops_with_message_before_logging_or_checkpointing(env, tmp_path):
    d = str(tmp_path / "run")
    args = [a if a != "2400" else "1440" for a in TINY]
    r = cli(env, *args, "--lr", "1e30", "--run-dir", d, "--quiet")  # the first update diverges
    assert r.returncode == 3, r.stderr
    err = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(err) == 1 and err[0].startswith("error: non-finite ") and "loss" in err[0], r.stderr
    assert "env steps 57-536" in err[0] and "no checkpoint was written yet" in err[0], err
    ck, rows = os.path.join(d, "checkpoints"), os.path.join(d, "metrics.jsonl")
    assert (not os.path.exists(rows) or not read_metrics(d)) and (not os.path.exists(ck) or os.listdir(ck) == [])
    assert json.load(open(os.path.join(d, "run_info.json")))["sessions"][-1]["status"] == "non-finite"


def _snapshot(d):
    out = {}
    for r, dirs, fs in os.walk(d):
        for n in dirs + fs:
            p = os.path.join(r, n)
            st = os.stat(p)
            out[p] = (st.st_mtime_ns, st.st_size,
                      hashlib.sha256(open(p, "rb").read()).hexdigest() if os.path.isfile(p) else None)
    return out


def test_existing_run_dir_is_refused_and_untouched(env, reference, tmp_path):
    before = _snapshot(reference)
    r = cli(env, *TINY, "--run-dir", reference)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"error: run dir {reference} exists: pass --resume {reference} to continue it "
        f"or --overwrite to delete it and start again"]
    # --resume with a flag that would change training is refused too, before anything is written
    r = cli(env, "--resume", reference, "--lr", "0.1")
    assert r.returncode == 2 and "--lr: cannot be changed on --resume" in r.stderr
    assert _snapshot(reference) == before
    other = tmp_path / "not_a_run"
    other.mkdir()
    (other / "precious.txt").write_text("x")
    from experiments.common import main

    assert main([*TINY, "--run-dir", str(other), "--overwrite"]) == 2
    assert (other / "precious.txt").read_text() == "x"


def test_tensorboard_has_the_same_scalars_as_metrics(reference):
    rows = read_metrics(reference)
    tb = read_tensorboard(os.path.join(reference, "tb"))
    want = {k for r in rows for k, v in r.items()
            if k not in ("env_steps", "time") and isinstance(v, (int, float)) and not isinstance(v, bool)}
    assert want and set(tb) == want
    for k in want:
        exp = [(r["env_steps"], r[k]) for r in rows if r.get(k) is not None]
        assert [s for s, _ in tb[k]] == [s for s, _ in exp], k
        np.testing.assert_allclose([v for _, v in tb[k]], [v for _, v in exp], rtol=1e-6, err_msg=k)


def test_tensorboard_reader_rejects_a_corrupt_record(reference, tmp_path):
    src = [f for f in os.listdir(os.path.join(reference, "tb")) if f.startswith("events")][0]
    data = bytearray(open(os.path.join(reference, "tb", src), "rb").read())
    data[-3] ^= 0xFF
    (tmp_path / src).write_bytes(bytes(data))
    with pytest.raises(ValueError, match="CRC"):
        read_tensorboard(str(tmp_path))


# --- fast, in-process -------------------------------------------------------------------------
def test_checkpointer_other_config_and_corruption_without_manifest(tmp_path):
    logs = []
    ck = Checkpointer(str(tmp_path / "checkpoints"), keep=5, log=logs.append)
    tmpl = {"a": jnp.zeros(1000), "n": jnp.zeros((), jnp.int32)}
    cfg = {"lr": 1e-3, "total_steps": 10}
    for s in (1, 2, 3):
        ck.save(s, {"a": jnp.arange(1000.0) * s, "n": jnp.array(s, jnp.int32)}, cfg)
    ck.save(4, tmpl, {"lr": 0.1, "total_steps": 10})
    # step 3: its manifest is gone (as after a kill right after orbax's rename) and its
    # array metadata is truncated: orbax's own error must still make it fall back
    os.remove(os.path.join(ck.step_dir(3), "jaxskills_files.json"))
    with open(os.path.join(ck.step_dir(3), "state", "_METADATA"), "r+b") as f:
        f.truncate(10)
    step, st, meta = ck.restore_latest(tmpl, {**cfg, "total_steps": 99})  # total_steps may change
    assert step == 2 and int(st["n"]) == 2 and float(st["a"][3]) == 6.0
    assert "4 is unusable: written with another config (differs in: lr)" in logs[0]
    assert "3 is unusable" in logs[1] and len(logs[1].splitlines()) == 1
    assert sorted(os.listdir(tmp_path / "checkpoints_unusable")) == ["3", "4"]
    assert ck.steps() == [1, 2]
    ck.save(3, {"a": jnp.ones(1000), "n": jnp.array(7, jnp.int32)}, cfg)  # the redone step
    assert int(ck.restore_latest(tmpl, cfg)[1]["n"]) == 7
    ck.close()


def test_a_checkpoint_from_before_a_config_field_existed_resumes_at_its_default(tmp_path):
    """A field added to Config after the run was written (skill_every, say) matches the old
    checkpoint where the resumed config has the field's default; any other value does not."""
    ck = Checkpointer(str(tmp_path / "checkpoints"), keep=2, log=lambda m: None)
    tmpl = {"n": jnp.zeros((), jnp.int32)}
    ck.save(1, {"n": jnp.array(5, jnp.int32)}, {"lr": 1e-3})  # no skill_every in it
    assert int(ck.restore_latest(tmpl, {"lr": 1e-3, "skill_every": 0})[1]["n"]) == 5
    logs = []
    ck.log = logs.append
    assert ck.restore_latest(tmpl, {"lr": 1e-3, "skill_every": 50}) is None
    assert "differs in: skill_every" in logs[0]
    ck.close()


def test_no_usable_checkpoint_changes_nothing(tmp_path):
    ck = Checkpointer(str(tmp_path / "c"), log=lambda m: None)
    ck.save(1, {"a": jnp.ones(3)}, {"lr": 1.0})
    assert ck.restore_latest({"a": jnp.zeros(3)}, {"lr": 2.0}) is None
    assert ck.steps() == [1] and not os.path.exists(tmp_path / "c_unusable")
    ck.close()


def test_validation_names_flags_one_line_each(capsys):
    from experiments.common import main

    assert main([*TINY, "--num-envs", "0", "--gamma", "2", "--keep-checkpoints", "0", "--run-dir", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert all(l.startswith("error: --") for l in err), err
    for flag in ("--num-envs", "--gamma", "--keep-checkpoints"):
        assert any(l.startswith(f"error: {flag}") for l in err), (flag, err)
    assert not os.path.exists("/nonexistent/x")
    import dataclasses

    from jaxskills.train.config import make_config, validate

    with pytest.raises(ValueError, match=r"^--lr must be a finite number, got nan$"):
        validate(dataclasses.replace(make_config("demo", "point_maze"), lr=float("nan")))
    with pytest.raises(ValueError, match=r"--fixed-skill must be in \[0, --num-skills \(10\)\), got 10"):
        validate(dataclasses.replace(make_config("demo", "point_maze"), fixed_skill=10))


def test_every_flag_in_help_has_a_default():
    import dataclasses

    from jaxskills.train.config import Config

    r = subprocess.run([sys.executable, "-m", "experiments.diayn_halfcheetah", "--help"], cwd=ROOT,
                       env=dict(os.environ, PYTHONPATH=ROOT), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    for f in dataclasses.fields(Config):
        if f.name not in ("env", "algo"):  # fixed by the experiment
            assert f"--{f.name.replace('_', '-')}" in text, f.name
    blocks = r.stdout.split("\n  --")[1:]
    assert blocks and all("(default:" in " ".join(b.split()) for b in blocks), [b for b in blocks if "(default:" not in b]


def test_checkpoint_policy_auto_and_by_time(tmp_path, monkeypatch):
    """Default (None): every interval for a small state; a big state (threshold patched to 0)
    checkpoints by wall time instead (5 min: here only at the end); --checkpoint-minutes applies."""
    from jaxskills.train import loop
    from tests.conftest import tiny

    cfg = tiny(total_steps=1600, log_every=400)
    steps = lambda d: sorted(int(n) for n in os.listdir(os.path.join(d, "checkpoints")) if n.isdigit())
    policy = loop.CheckpointPolicy(keep=10)
    loop.train(cfg, str(tmp_path / "a"), quiet=True, checkpoints=policy, evaluate=False)
    ends = [56 + 400 * i for i in (1, 2, 3, 4)]  # after the fill-up's 7 iterations of 8 envs
    assert steps(tmp_path / "a") == ends
    monkeypatch.setattr(loop, "AUTO_EVERY_INTERVAL_BYTES", 0)
    loop.train(cfg, str(tmp_path / "b"), quiet=True, checkpoints=policy, evaluate=False)
    assert steps(tmp_path / "b") == ends[-1:]
    loop.train(cfg, str(tmp_path / "c"), quiet=True, checkpoints=loop.CheckpointPolicy(every=0, minutes=1e-9, keep=10),
               evaluate=False)
    assert steps(tmp_path / "c") == ends


def test_progress_leaves_a_mid_run_compile_out_of_steps_per_sec(capsys):
    """The progress line's steps/s (and so its ETA) count training time only: a compile mid-run
    (e.g. a program compiled after the first update) is excluded."""
    from jaxskills.train.logging import Progress

    p = Progress(100)
    p.update(0, {})
    p.t0 -= 10.0  # 10 s since the first update ...
    p.exclude(5.0)  # ... of which 5 s compiling
    p.update(50, {})
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert " 10 steps/s" in line and "ETA 0m05s" in line, line


def test_the_commit_a_copy_of_the_tree_names(monkeypatch):
    """A tree copied to another machine names its commit in $JAXSKILLS_COMMIT: the run records that,
    with its dirtiness unknown, not what the copy's own .git says."""
    from jaxskills.train import rundir

    monkeypatch.delenv(rundir.COMMIT_ENV, raising=False)
    own = rundir.code_commit()
    monkeypatch.setenv(rundir.COMMIT_ENV, "0123456789abcdef0123456789abcdef01234567")
    assert rundir.code_commit() == "0123456789abcdef0123456789abcdef01234567" != own
    assert rundir.code_commit(short=True) == "0123456" and rundir.code_dirty() is None
