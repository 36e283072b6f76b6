"""Continuous skill spaces through the whole path (issue 43): a continuous run resumes exactly,
the report of one colours its x-y traces by skill direction, DADS over skill vectors (its reward
by hand, a short run), and finetuning / the controller over skill vectors (the controller's
action a D-vector; a controller run resumes exactly).

The skill run for finetuning and the controller is made by hand, as in tests/test_skills_use.py:
2-D continuous skills on test_point_goal (goal (1, 1)) whose deterministic policy moves along
its skill vector, a = tanh(3 z), so the north-east compass direction heads for the goal."""
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskills.train.logging import TIMING_KEYS
from jaxskills.train.loop import train
from jaxskills.train.rundir import read_metrics
from tests.conftest import tiny

CONT = dict(skills="continuous", total_steps=480, log_every=240, hidden=(16, 16), disc_hidden=(16,),
            batch_size=16, min_replay=32, buffer_size=1000)


def _strip(d):
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in read_metrics(d)]


def full_and_resumed(tmp, **kw):
    """The same tiny continuous run uninterrupted (full) and stopped after one interval, then
    resumed (cut) -> (full dir, its eval, cut dir, its eval)."""
    cfg = tiny(**{**CONT, **kw})
    full, cut = str(tmp / "full"), str(tmp / "cut")
    ev_full = train(cfg, full, quiet=True)[3]
    assert train(cfg, cut, quiet=True, stop_after_chunks=1)[3] is None
    ev_cut = train(cfg, cut, resume=True, quiet=True)[3]
    return full, ev_full, cut, ev_cut


def assert_same_continuation(full, ev_full, cut, ev_cut):
    """Bit-equal: every logged number (less timings) and every evaluated number."""
    assert len(_strip(cut)) == len(_strip(full)) >= 2 and _strip(cut) == _strip(full)
    assert sorted(ev_cut) == sorted(ev_full)
    for k in ev_full:
        np.testing.assert_array_equal(np.asarray(ev_cut[k]), np.asarray(ev_full[k]), err_msg=k)


@pytest.fixture(scope="module")
def metra_runs(tmp_path_factory):
    return full_and_resumed(tmp_path_factory.mktemp("metra"), algo="metra", skill_dim=2, num_skills=8)


def test_continuous_metra_run_resumes_exactly(metra_runs):
    full, ev_full, cut, ev_cut = metra_runs
    assert_same_continuation(*metra_runs)
    # what was evaluated: the 8 compass directions (eval.json's skill_vectors), unit length
    z = np.asarray(ev_full["skill_vectors"])
    assert z.shape == (8, 2)
    np.testing.assert_allclose(z[2], [0.0, 1.0], atol=1e-6)
    # the learning moved (a resumed run that re-initialised would differ from the first interval on)
    rows = _strip(full)
    assert rows[0]["dual_lambda"] != rows[-1]["dual_lambda"]


def test_continuous_dads_runs_over_skill_vectors(tmp_path):
    """DADS over 3-D skill vectors trains and evaluates (its reward's L alternatives drawn from the
    prior; the reward's numbers are checked by hand below)."""
    cfg = tiny(**{**CONT, "algo": "dads", "skill_dim": 3, "num_skills": 4, "dads_alternatives": 10})
    _, _, rows, ev = train(cfg, str(tmp_path / "run"), quiet=True)
    z = np.asarray(ev["skill_vectors"])
    assert z.shape == (4, 3) and np.allclose(np.linalg.norm(z, axis=-1), 1.0, rtol=1e-5)
    assert len(ev["disc_acc"]) == 4 and all(0.0 <= a <= 1.0 for a in ev["disc_acc"])
    assert len(rows) == 2 and all(np.isfinite(r["dads_reward"]) and np.isfinite(r["dyn_loss"]) for r in rows)


# --- the report ---------------------------------------------------------------------------------
def test_direction_colours_follow_the_angle_of_the_first_two_components():
    from matplotlib.colors import rgb_to_hsv

    from jaxskills.analysis.plots import direction_colors, skill_angles

    a = np.arange(8) * np.pi / 4
    z2 = np.stack([np.cos(a), np.sin(a)], -1)
    np.testing.assert_allclose(skill_angles(z2), a, atol=1e-9)
    hue = rgb_to_hsv(direction_colors(z2)[:, :3])[:, 0]
    np.testing.assert_allclose(hue, a / (2 * np.pi), atol=1e-6)  # hue = angle / 2π: E red, W cyan
    # D > 2: the direction of the projection on (z1, z2); the other components do not change it
    z3 = np.concatenate([2 * z2, np.linspace(-3, 3, 8)[:, None]], -1)
    np.testing.assert_allclose(direction_colors(z3), direction_colors(z2), atol=1e-9)


def test_report_of_a_continuous_run_colours_traces_by_skill_direction(metra_runs):
    from matplotlib.colors import rgb_to_hsv
    from PIL import Image

    from jaxskills.analysis.report import make_report

    full = metra_runs[0]
    s = make_report(full, escape_steps=10, escape_random=2, untrained_steps=10, untrained_episodes=4,
                    gif_skills=1, gif_frames=4, frame_height=48, frame_width=64, row_frames=3, quiet=True)
    K = 8
    assert s["skills"]["space"] == "continuous" and s["skills"]["dim"] == 2
    np.testing.assert_allclose(s["skills"]["vectors"], json.load(open(os.path.join(full, "eval.json")))
                               ["skill_vectors"], atol=1e-6)
    rows = s["per_skill"]
    assert len(rows) == K and [r["direction_deg"] for r in rows] == [45.0 * k for k in range(K)]
    assert rows[1]["skill_vector"] == [0.7071, 0.7071]
    # every other part ran on the vectors: classification, escape tests (every skill from every
    # settled state), untrained reachability
    c = s["classification"]
    assert c["n_options"] == K and c["unrecoverable"] + c["semi-recoverable"] + c["recoverable"] == K
    assert all("skills_max_position" in r for r in rows)
    page = open(os.path.join(full, "report.html")).read()
    assert "coloured by direction" in page and "continuous, D = 2" in page
    # the trace figure: the colour wheel paints every hue; a qualitative map would give a few
    px = np.asarray(Image.open(os.path.join(full, s["files"]["xy"])).convert("RGB"), np.float64) / 255
    hsv = rgb_to_hsv(px.reshape(-1, 3))
    vivid = hsv[(hsv[:, 1] > 0.6) & (hsv[:, 2] > 0.5)]
    assert len(np.unique((vivid[:, 0] * 36).astype(int))) >= 30
    for name in ("skills", "final_poses", "gif_0"):
        assert os.path.exists(os.path.join(full, s["files"][name])), name


# --- DADS over skill vectors ----------------------------------------------------------------------
def test_dads_continuous_reward_where_the_answer_is_known():
    """A one-layer model μ(s, z) = c·z over 2-D skill vectors (unit running statistics): the
    reward is log(L+1) − log(1 + Σ_i exp(½|Δ − c z|² − ½|Δ − c z_i|²)) with the alternatives z_i
    the unit vectors `alternatives` draws from the prior; 0 where the model ignores z."""
    from jaxskills.objectives.dads import DadsObjective, DadsSpec
    from tests.test_metra import batch

    L, c = 16, 2.0
    o = DadsObjective(DadsSpec(2, hidden=(), alternatives=L, skills="continuous", skill_dim=2), 2)
    st = o.init(jax.random.PRNGKey(0))
    w = jnp.concatenate([jnp.zeros((2, 2)), c * jnp.eye(2)], 0)  # inputs [s, z] → μ = c z
    st = st.replace(params=[{"w": w, "b": jnp.zeros(2)}])
    z = jnp.array([[1.0, 0.0], [0.6, 0.8]])
    delta = np.array([[2.0, 0.0], [0.0, 0.0]])  # row 0: exactly skill 0's mean; row 1: a move of 0
    b = batch(np.zeros((2, 2)), delta, [0, 0]).replace(z=z)
    key = jax.random.PRNGKey(5)
    alt = np.asarray(o.alternatives(key, z))
    assert alt.shape == (2, L, 2)
    np.testing.assert_allclose(np.linalg.norm(alt, axis=-1), 1.0, rtol=1e-5)  # from the prior
    own = -0.5 * np.sum((delta - c * np.asarray(z)) ** 2, -1)
    oth = -0.5 * np.sum((delta[:, None] - c * alt) ** 2, -1)
    want = np.log(L + 1.0) - np.log(1 + np.exp(oth - own[:, None]).sum(-1))
    got = np.asarray(o.reward(st, b, key))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    assert got[0] > 1.0 and abs(got[1]) < 1e-5  # skill 0 recognised; a still point tells no skill
    st0 = st.replace(params=[{"w": jnp.zeros((4, 2)), "b": jnp.ones(2)}])
    np.testing.assert_allclose(o.reward(st0, b, key), [0.0, 0.0], atol=1e-6)
    # the policy sees obs ⊕ z; evaluation: the K = 2 fixed vectors (E, NE), scored among themselves
    assert o.policy_input_size == 4
    z = o.eval_skills(1)
    np.testing.assert_allclose(z, [[1, 0], [np.sqrt(.5), np.sqrt(.5)]], atol=1e-6)
    obs = jnp.stack([jnp.cumsum(jnp.tile(c * z[k], (4, 1)), 0) for k in range(2)])  # skill k moves by c z_k
    acc = o.eval_accuracy(st, jnp.concatenate([obs, obs]), jnp.concatenate([z, z]), jnp.ones((4, 4), bool))
    np.testing.assert_array_equal(acc, [1.0, 1.0, 1.0, 1.0])  # (2 episodes of 2 skills: own = i mod 2)


# --- finetune and the controller ------------------------------------------------------------------
def hand_set_vector_policy(params, obs_size):
    """Hidden units 0-3 of both layers carry relu(±z1), relu(±z2); the output's mean is 3 z, log-std
    −1: the deterministic action tanh(3 z) moves along the skill vector."""
    p = jax.tree.map(np.array, params)
    d0, d1, d2 = (p["params"]["MLP_0"][f"Dense_{i}"] for i in range(3))
    sign = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], np.float32)
    d0["kernel"][:, :4] = 0
    d0["kernel"][obs_size:obs_size + 2, :4] = sign.T
    d0["bias"][:4] = 0
    d1["kernel"][:, :4] = 0
    d1["kernel"][:4, :] = 0
    d1["kernel"][np.arange(4), np.arange(4)] = 1
    d1["bias"][:4] = 0
    d2["kernel"][:] = 0
    d2["kernel"][:4, :2] = 3 * sign
    d2["bias"][:] = np.array([0, 0, -1, -1], np.float32)
    return jax.tree.map(jnp.asarray, p)


@pytest.fixture(scope="module")
def vector_skill_run(tmp_path_factory):
    """A METRA run dir over 2-D skill vectors (config.json + one checkpoint) holding the hand-set
    policy; its 8 evaluated skills are the compass directions, NE (skill 1) the best."""
    from jaxskills.train.checkpoint import Checkpointer
    from jaxskills.train.config import config_dict
    from jaxskills.train.trainer import Trainer

    d = str(tmp_path_factory.mktemp("vskills"))
    cfg = tiny(algo="metra", skills="continuous", skill_dim=2, num_skills=8, num_envs=16, total_steps=800)
    tr = Trainer(cfg)
    ts = tr.init()
    ts = ts.replace(sac=ts.sac.replace(policy=hand_set_vector_policy(ts.sac.policy, tr.obs_size)))
    with open(os.path.join(d, "config.json"), "w") as f:
        json.dump(config_dict(cfg), f)
    ck = Checkpointer(os.path.join(d, "checkpoints"))
    ck.save(800, ts, config_dict(cfg))
    ck.close()
    ret = np.asarray(tr.evaluate(ts)["return"])
    assert int(np.argmax(ret)) == 1 and ret[1] > np.delete(ret, 1).max() + 3, ret  # as designed
    return d, ret


def test_finetune_holds_the_best_skill_vector_and_a_given_one(vector_skill_run, tmp_path, capsys):
    from jaxskills.objectives.registry import make_objective
    from jaxskills.train import transfer
    from jaxskills.train.config import ConfigError

    src, src_ret = vector_skill_run
    run = str(tmp_path / "ft")
    res = transfer.finetune(src, run, dict(total_steps=240, log_every=120, batch_size=32, min_replay=32),
                            baseline=False, quiet=False)
    assert "finetuning skill vector 1 of the 8 evaluated (0.707, 0.707)" in capsys.readouterr().err
    sel = res["selection"]
    assert sel["best_skill"] == 1
    np.testing.assert_allclose(sel["skill_vector"], [np.sqrt(.5), np.sqrt(.5)], rtol=1e-6)
    np.testing.assert_allclose(sel["skill_returns"], src_ret, rtol=1e-5)
    assert json.load(open(os.path.join(run, "finetune.json")))["skill_vector"] == sel["skill_vector"]
    tr, ts, rows, ev = res["finetune"]
    assert tr.cfg.algo == "sac" and tr.cfg.skills == "continuous" and tr.cfg.fixed_skill == 1
    # the warm start's first evaluation is the chosen skill's return; the held skill is the NE vector
    np.testing.assert_allclose(float(np.asarray(tr.evaluate(tr.init())["return"])[1]), src_ret[1], rtol=1e-5)
    z = tr.objective.sample_option((), jax.random.PRNGKey(0), jnp.zeros((5, tr.obs_size)))
    np.testing.assert_allclose(z, np.tile(sel["skill_vector"], (5, 1)), rtol=1e-6)
    assert np.isfinite(ev["return"][1])
    # a given vector (--skill-vector) is held at unit length, in evaluation's row --fixed-skill
    cfg = transfer.skill_config(tr.cfg, skill_vector=(3.0, 4.0), fixed_skill=0)
    obj = make_objective(cfg, tr.obs_size)
    np.testing.assert_allclose(obj.held_vector(), [0.6, 0.8], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(obj.eval_skills(2))[[0, 8]], [[0.6, 0.8]] * 2, rtol=1e-6)
    with pytest.raises(ConfigError, match="^--skill-vector has 3 components; --skill-dim is 2$"):
        transfer.finetune(src, str(tmp_path / "bad"), dict(skill_vector=(1.0, 0.0, 0.0)), baseline=False,
                          quiet=True)


CTL = dict(switch_every=5, total_steps=2400, log_every=1200, utd=0.25, batch_size=64, min_replay=64)


@pytest.fixture(scope="module")
def vector_controller(vector_skill_run, tmp_path_factory):
    """A controller run over the hand-set skill vectors -> (run dir, trainer, state, rows, eval)."""
    from jaxskills.train import transfer

    d = str(tmp_path_factory.mktemp("vctl") / "full")
    return (d, *transfer.control(vector_skill_run[0], d, dict(CTL), quiet=True))


def test_controller_over_skill_vectors_acts_with_a_unit_d_vector_every_k_steps(vector_controller):
    from jaxskills.objectives.controller import VectorController, rollout

    _, tr, ts, rows, ev = vector_controller
    k = CTL["switch_every"]
    obj = tr.objective
    assert isinstance(obj, VectorController) and obj.meta.action_size == 2
    # training: the meta action a ∈ (−1, 1)^D is what the segments store; the skill fed is a/|a|
    a = obj.sample_option(ts.obj, jax.random.PRNGKey(1), jnp.zeros((6, tr.obs_size)))
    assert a.shape == (6, 2) and float(jnp.max(jnp.abs(a))) <= 1.0
    n = int(ts.obj.segs.size)
    assert n > 100 and np.all(np.asarray(ts.obj.segs.data.length[:n]) == k)
    np.testing.assert_allclose(obj.policy_input(jnp.zeros((6, 2)), a, jnp.zeros(6, jnp.int32))[:, 2:],
                               a / jnp.linalg.norm(a, axis=-1, keepdims=True), rtol=1e-5)
    # evaluation: a unit D-vector per step, re-chosen only at multiples of k
    for mode in ("greedy", "uniform"):
        _, z, _ = rollout(tr, ts, jax.random.PRNGKey(0), 8, mode)
        z = np.asarray(z)
        assert z.shape == (8, tr.venv.episode_length, 2)
        np.testing.assert_allclose(np.linalg.norm(z, axis=-1), 1.0, rtol=1e-5)
        change = np.any(z[:, 1:] != z[:, :-1], (0, 2))
        assert not change[np.arange(1, z.shape[1]) % k != 0].any()
        if mode == "uniform":
            assert change.any()
    assert len(ev["mean_skill_vector"]) == 2 and 0.0 <= ev["mean_skill_vector_length"] <= 1.0 + 1e-6
    assert "skill_usage" not in ev and ev["best_skill"] == 1
    assert all(np.isfinite(r["meta_q_loss"]) and np.isfinite(r["meta_alpha"]) for r in rows)
    # it learns to head for the goal: better than skills drawn from the prior (seed 0 at 2,400
    # steps; seeds 2 and 3 by 26-29 as well, seed 1 only by 4,800 steps)
    assert ev["controller_return"] > ev["random_skills_return"] + 5, ev


def test_controller_over_skill_vectors_resumes_exactly(vector_skill_run, vector_controller, tmp_path):
    from jaxskills.train import transfer

    full, ev_full = vector_controller[0], vector_controller[4]
    cut = str(tmp_path / "cut")
    assert transfer.control(vector_skill_run[0], cut, dict(CTL), quiet=True, stop_after_chunks=1)[3] is None
    ev_cut = transfer.control(None, cut, {}, resume=True, quiet=True)[3]
    assert len(_strip(cut)) == 2 and _strip(cut) == _strip(full)
    assert ev_cut["controller_return"] == ev_full["controller_return"]
    assert ev_cut["mean_skill_vector"] == ev_full["mean_skill_vector"]
