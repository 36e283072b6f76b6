"""Putting skills to work: finetuning the best skill, and a controller over frozen skills.

The skill run is made by hand: 4 DIAYN skills on test_point_goal (goal (1, 1)) whose policies
move at full speed in the four diagonal directions, skill 0 toward the goal (≈ −28 per episode:
it overshoots), the others away from it (≈ −75 to −100); a uniformly random skill every 5 steps
scores ≈ −45, the optimum ≈ −13.
"""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskills.analysis.plots import comparison_figure
from jaxskills.train import transfer
from jaxskills.train.checkpoint import Checkpointer
from jaxskills.train.config import config_dict
from jaxskills.train.trainer import Trainer
from tests.conftest import tiny
from tests.test_cli import assert_strict_json_tree, strict_load

DIRS = np.array([[1, 1], [-1, -1], [1, -1], [-1, 1]], np.float32)  # skill z moves along DIRS[z]
BUDGET = dict(total_steps=3840, log_every=960, utd=0.5, batch_size=128, min_replay=128, alpha=0.02)


def hand_set_policy(params, K, obs_size):
    """Hidden unit z of both layers carries one-hot(z); the output's mean is 3·DIRS[z], log-std −1.
    Units ≥ K keep their random weights (output weights 0), so SAC can still learn through them."""
    p = jax.tree.map(np.array, params)
    d0, d1, d2 = (p["params"]["MLP_0"][f"Dense_{i}"] for i in range(3))
    d0["kernel"][:, :K] = 0
    d0["kernel"][obs_size + np.arange(K), np.arange(K)] = 1
    d1["kernel"][:, :K] = 0
    d1["kernel"][:K, :] = 0
    d1["kernel"][np.arange(K), np.arange(K)] = 1
    d2["kernel"][:] = 0
    d2["kernel"][:K, :2] = 3 * DIRS
    d2["bias"][:] = np.array([0, 0, -1, -1], np.float32)
    return jax.tree.map(jnp.asarray, p)


@pytest.fixture(scope="module")
def skill_run(tmp_path_factory):
    """A DIAYN run dir (config.json + one checkpoint) holding the hand-set skills."""
    d = str(tmp_path_factory.mktemp("skills"))
    cfg = tiny(num_envs=16, num_skills=4, hidden=(32, 32), total_steps=800, log_every=400)
    tr = Trainer(cfg)
    ts = tr.init()
    ts = ts.replace(sac=ts.sac.replace(policy=hand_set_policy(ts.sac.policy, 4, tr.obs_size)))
    with open(os.path.join(d, "config.json"), "w") as f:
        json.dump(config_dict(cfg), f)
    ck = Checkpointer(os.path.join(d, "checkpoints"))
    ck.save(800, ts, config_dict(cfg))
    ck.close()
    ev = tr.evaluate(ts)
    ret = np.asarray(ev["return"])
    assert int(np.argmax(ret)) == 0 and ret[0] > ret[1:].max() + 20, ret  # the task is as designed
    return d, ret


def test_finetune_starts_from_the_best_skill_and_improves(skill_run, tmp_path, capsys):
    src, src_ret = skill_run
    run = str(tmp_path / "ft")
    res = transfer.finetune(src, run, dict(BUDGET), baseline=True, quiet=False)
    comparison_figure(run)  # as python -m experiments.finetune draws it
    assert f"finetuning skill 0 of 4: the best deterministic return on test_point_goal, {src_ret[0]:.4g}" \
        in capsys.readouterr().err  # which skill, and why
    sel = res["selection"]
    assert sel["best_skill"] == 0
    np.testing.assert_allclose(sel["skill_returns"], src_ret, rtol=1e-5)
    # the finetune run's own first evaluation: its trainer's evaluate of its initial state
    tr, ts, rows, ev = res["finetune"]
    assert tr.cfg.algo == "sac" and tr.cfg.fixed_skill == 0 and tr.cfg.skills_from == os.path.abspath(src)
    first = float(np.asarray(tr.evaluate(tr.init())["return"])[0])
    np.testing.assert_allclose(first, src_ret[0], rtol=1e-5)
    # a fresh SAC init is a different policy: the warm start is what makes them equal
    cold = Trainer(tr.cfg)
    assert abs(float(np.asarray(cold.evaluate(cold.init())["return"])[0]) - src_ret[0]) > 1.0
    final = ev["return"][0]
    assert final > first + 7, (first, final, [r["ep_return"] for r in rows])
    for f in ("config.json", "metrics.jsonl", "eval.json", "finetune.json", "comparison.json",
              "comparison.png", "baseline/config.json", "baseline/eval.json"):
        assert os.path.exists(os.path.join(run, f)), f
    from jaxskills.analysis.report import make_report

    rep = make_report(run, no_frames=True, untrained_episodes=4, escape_random=2, escape_steps=10,
                      quiet=True)  # the report of a finetune run shows the comparison
    assert rep["comparison"]["skill"] == 0
    page = open(os.path.join(run, "report.html")).read()
    assert "vs SAC from scratch" in page and page.count("<img") >= 1
    comp = json.load(open(os.path.join(run, "comparison.json")))
    assert comp["finetune"]["final_return"] == pytest.approx(final)
    assert len(comp["scratch"]["train_ep_return"]) == len(rows) == 4
    files = assert_strict_json_tree(run)  # eval.json's disc_acc (no discriminator) is null, not NaN
    assert {"config.json", "run_info.json", "eval.json", "finetune.json", "comparison.json", "summary.json",
            "baseline/eval.json"} <= set(files), files
    assert strict_load(os.path.join(run, "eval.json"))["disc_acc"][0] is None


def test_controller_switches_every_k_and_beats_random_skills(skill_run, tmp_path):
    src, src_ret = skill_run
    k = 5  # episode_length 30: six segments per episode
    run = str(tmp_path / "ctl")
    tr, ts, rows, ev = transfer.control(src, run, dict(switch_every=k, total_steps=4800, log_every=1600,
                                                       utd=0.25, batch_size=64, min_replay=64), quiet=True)
    # frozen skills: the SAC networks are still the skill run's
    src_pol = transfer.load_skills(src)[1].policy
    assert all(bool(jnp.all(a == b)) for a, b in zip(jax.tree.leaves(src_pol), jax.tree.leaves(ts.sac.policy)))
    # in training: every stored segment lasted exactly k steps, and options end every k steps
    segs = ts.obj.segs
    n = int(segs.size)
    assert n > 500 and np.all(np.asarray(segs.data.length[:n]) == k)
    assert all(r["mean_option_length"] == k for r in rows) and int(jnp.max(ts.opt.t)) < k
    # in evaluation: the skill changes only at multiples of k (and does change for random choices)
    from jaxskills.objectives.controller import rollout

    for mode in ("greedy", "uniform"):
        _, z, _ = rollout(tr, ts, jax.random.PRNGKey(0), 8, mode)
        z = np.asarray(z)
        change = np.any(z[:, 1:] != z[:, :-1], 0)  # between step t and t+1
        assert not change[np.arange(1, z.shape[1]) % k != 0].any()
        if mode == "uniform":
            assert change.any()
    # the controller beats a uniformly random choice of skills and is at least the best single skill
    assert ev["controller_return"] > ev["random_skills_return"] + 10, ev
    assert ev["controller_return"] >= ev["best_skill_return"] - 1, ev
    assert ev["best_skill"] == 0
    on_disk = json.load(open(os.path.join(run, "eval.json")))
    assert on_disk["controller_return"] == pytest.approx(ev["controller_return"])


def test_controller_run_resumes_exactly(skill_run, tmp_path):
    """A controller run stopped after one interval and resumed (--resume path: the run's own
    checkpoint, not the skill run) ends with the same metrics and eval as an uninterrupted one."""
    from jaxskills.train.logging import TIMING_KEYS
    from jaxskills.train.rundir import read_metrics

    src, _ = skill_run
    ch = dict(switch_every=5, total_steps=1600, log_every=800, utd=0.25, batch_size=64, min_replay=64)
    full = str(tmp_path / "full")
    ev_full = transfer.control(src, full, dict(ch), quiet=True)[3]
    cut = str(tmp_path / "cut")
    assert transfer.control(src, cut, dict(ch), quiet=True, stop_after_chunks=1)[3] is None
    ev_cut = transfer.control(None, cut, {}, resume=True, quiet=True)[3]
    strip = lambda d: [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in read_metrics(d)]
    assert len(strip(cut)) == 2 and strip(cut) == strip(full)
    assert ev_cut["controller_return"] == ev_full["controller_return"]
    for d in (full, cut):
        assert "eval.json" in assert_strict_json_tree(d)


def test_skills_from_on_the_generic_command_line_starts_from_that_run(skill_run, tmp_path, monkeypatch):
    """`python -m experiments.common --skills-from RUN` trains from RUN's SAC networks, as
    experiments.finetune does; a path without a run is a flag error."""
    import jaxskills.train.loop as loop
    from experiments.common import main

    got = {}
    monkeypatch.setattr(loop, "train", lambda cfg, run_dir, **kw: got.update(cfg=cfg, **kw))
    argv = ["--preset", "demo", "--env", "test_point_goal", "--algo", "sac", "--num-skills", "4",
            "--hidden", "32,32", "--num-envs", "16", "--quiet"]
    assert main([*argv, "--skills-from", skill_run[0], "--run-dir", str(tmp_path / "a")]) == 0
    tr = got["trainer"]
    assert isinstance(tr, transfer.WarmStart) and got["cfg"].skills_from == skill_run[0]
    _, sac, _ = transfer.load_skills(skill_run[0])
    for a, b in zip(jax.tree.leaves(tr.init().sac.policy), jax.tree.leaves(sac.policy)):
        np.testing.assert_array_equal(a, b)
    assert main([*argv, "--skills-from", str(tmp_path / "none"), "--run-dir", str(tmp_path / "b")]) == 2


def test_a_path_without_a_run_is_one_line_naming_its_flag(tmp_path, capsys):
    """--resume / --skills-from / --from at a dir without config.json: exit 2, one line, the flag."""
    from experiments.common import main
    from experiments.skills_cli import main as skills_main

    none = str(tmp_path / "none")
    for run, flag in ((lambda: main(["--resume", none]), "--resume"),
                      (lambda: main(["--skills-from", none, "--algo", "sac", "--run-dir", str(tmp_path / "b")]),
                       "--skills-from"),
                      (lambda: skills_main(["--from", none], kind="finetune", description=""), "--from"),
                      (lambda: skills_main(["--resume", none], kind="controller", description=""), "--resume")):
        assert run() == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"error: {flag} {none}: no config.json there (not a run dir)"], err


# --- the Python API: load_skills ---------------------------------------------------------------
def test_load_skills_acts_as_the_run_was_trained(skill_run, tmp_path):
    """load_skills reads the checkpoint: each skill's deterministic action is tanh(3·DIRS[z]),
    one observation or a batch; its rollout moves along DIRS[z]; its frames are images."""
    from jaxskills import load_skills

    d, _ = skill_run
    skills = load_skills(d)
    assert skills.num_skills == 4 and skills.step == 800
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 2)).astype(np.float32)
    want = np.tanh(3 * DIRS)
    np.testing.assert_allclose(skills.act(obs, np.arange(4)), want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(skills.act(obs[1], 2), want[2], rtol=1e-5, atol=1e-5)
    ep = skills.rollout(1, steps=5)
    step = np.diff(ep["pos"][0], axis=0)
    np.testing.assert_allclose(step, np.broadcast_to(0.1 * want[1], step.shape), atol=1e-5)
    fr = skills.frames(0, n=3, height=48, width=64)
    assert fr.shape == (3, 48, 64, 3) and fr.dtype == np.uint8 and fr.std() > 0
    assert os.path.getsize(skills.render(0, str(tmp_path / "s.gif"), n=3, height=48, width=64)) > 0
    with pytest.raises(ValueError, match="skills 0..3"):
        skills.act(obs, 4)
    with pytest.raises(ValueError, match="size 2"):
        skills.act(np.zeros(3), 0)
    for bad in (tmp_path / "nowhere", tmp_path):
        with pytest.raises(FileNotFoundError) as e:
            load_skills(str(bad))
        assert str(bad) in str(e.value) and "\n" not in str(e.value)


def test_readme_python_api_runs(tmp_path, monkeypatch):
    """The README's Python API block, as written, with tiny sizes: it trains, checkpoints as the
    command line does, loads the skills, acts, rolls out and renders."""
    import re

    from jaxskills.train import config

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(root, "README.md")) as f:
        text = f.read()
    code = re.search(r"## Python API\n\n```python\n(.*?)```", text, re.S).group(1)
    make = config.make_config
    small = dict(num_envs=4, num_skills=4, batch_size=16, buffer_size=400, min_replay=16, log_every=40,
                 hidden=(8, 8), disc_hidden=(8, 8), total_steps=120, episode_length=20)
    monkeypatch.setattr(config, "make_config", lambda *a, **kw: make(*a, **{**kw, **small}))
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    run = tmp_path / "runs" / "my_maze"
    assert sorted(os.listdir(run / "checkpoints"), key=int) == ["52", "92", "132"]  # every interval, as the CLI
    assert (run / "eval.json").exists() and os.path.getsize(run / "skill_3.gif") > 0
