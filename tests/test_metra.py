"""METRA, LSD and DADS (issue 43): the rewards and constraints on hand-built batches, the dual
variable's direction, LSD's spectral norms, DADS's reward where the answer is known, and short
runs of each through the CLI. CPU, small."""
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskills.objectives.base import Transition
from jaxskills.objectives.dads import DadsObjective, DadsSpec, dads_reward, gaussian_log_q
from jaxskills.objectives.metra import (MetraObjective, MetraSpec, dual_loss, dual_penalty, metra_reward)
from jaxskills.objectives.skill_vectors import centred_one_hot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def batch(obs, next_obs, z):
    obs, next_obs = jnp.asarray(obs, jnp.float32), jnp.asarray(next_obs, jnp.float32)
    n = obs.shape[0]
    f = jnp.zeros(n, bool)
    return Transition(obs, jnp.zeros((n, 2)), next_obs, jnp.asarray(z, jnp.int32), obs,
                      jnp.ones(n, jnp.int32), jnp.zeros(n), f, f, f, ())


def identity_phi(state, d):
    """METRA's state with φ = the identity on R^d (one layer, W = I, b = 0)."""
    return state.replace(phi=[{"w": jnp.eye(d), "b": jnp.zeros(d)}])


# --- METRA ------------------------------------------------------------------------------------
def test_centred_one_hot_is_zero_mean_with_a_hot_entry_of_one():
    v = np.asarray(centred_one_hot(jnp.arange(4), 4))
    np.testing.assert_allclose(v.sum(1), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.diag(v), 1.0, rtol=1e-6)
    np.testing.assert_allclose(v[0, 1:], -1 / 3, rtol=1e-6)


def test_metra_reward_and_penalty_on_a_hand_built_batch():
    """φ = identity on R^3 (D = 3 skills): Δφ = s' − s, z the centred one-hot (1, −½, −½) etc."""
    o = MetraObjective(MetraSpec(3, hidden=()), 3)
    st = identity_phi(o.init(jax.random.PRNGKey(0)), 3)
    s = np.zeros((3, 3))
    s1 = np.array([[0.5, 0.0, 0.0],   # skill 0 moves 0.5 along its own axis: r = 0.5, ‖Δ‖² = 0.25
                   [0.0, 0.0, 2.0],   # skill 1 moves 2 along skill 2's axis: r = −1, ‖Δ‖² = 4
                   [1.0, 1.0, 1.0]])  # skill 2 along the all-ones: r = 1 − ½ − ½ = 0, ‖Δ‖² = 3
    b = batch(s, s1, [0, 1, 2])
    np.testing.assert_allclose(o.reward(st, b), [0.5, -1.0, 0.0], atol=1e-6)
    pen = dual_penalty(jnp.asarray(s), jnp.asarray(s1), 1e-3)
    np.testing.assert_allclose(pen, [1e-3, -3.0, -2.0], atol=1e-6)  # min(ε, 1 − ‖Δ‖²)
    np.testing.assert_allclose(metra_reward(jnp.asarray(s), jnp.asarray(s1), centred_one_hot(b.z, 3)),
                               [0.5, -1.0, 0.0], atol=1e-6)
    # φ's loss: −mean(r + λ·penalty), λ = 30 at init
    r, new, m = o.reward_and_update(st, b, jax.random.PRNGKey(1))
    np.testing.assert_allclose(r, [0.5, -1.0, 0.0], atol=1e-6)  # before the step
    want = -(np.mean([0.5, -1.0, 0.0]) + 30 * np.mean([1e-3, -3.0, -2.0]))
    np.testing.assert_allclose(m["phi_loss"], want, rtol=1e-5)
    np.testing.assert_allclose(m["dual_lambda"], 30.0, rtol=1e-6)
    np.testing.assert_allclose(m["dual_penalty"], np.mean([1e-3, -3.0, -2.0]), rtol=1e-5)


def test_lambda_rises_while_the_constraint_is_violated_and_falls_while_it_holds():
    o = MetraObjective(MetraSpec(2, hidden=(), lr=1e-2), 2)
    st = o.init(jax.random.PRNGKey(0))
    far = batch(np.zeros((4, 2)), 3 * np.eye(2)[[0, 1, 0, 1]], [0, 1, 0, 1])  # ‖Δ‖² = 9 > 1
    near = batch(np.zeros((4, 2)), 0.01 * np.eye(2)[[0, 1, 0, 1]], [0, 1, 0, 1])  # ‖Δ‖² = 1e-4

    def lam_after(b, n=20):
        s = identity_phi(st, 2)
        for _ in range(n):  # φ held at the identity: only λ moves
            s = identity_phi(o.update(s, b, None)[0], 2)
        return float(jnp.exp(s.log_lam))

    assert lam_after(far) > 30.0 * 1.1
    assert lam_after(near) < 30.0 / 1.1
    # the sign of the dual gradient: d/dlogλ [log λ · mean(penalty)] = mean(penalty)
    assert float(jax.grad(dual_loss)(jnp.log(30.0), jnp.array([-2.0, 0.5]))) == pytest.approx(-0.75)


def test_metra_phi_learns_to_keep_the_constraint_while_raising_the_reward():
    """On batches where skill k moves by 2 along axis k, φ (linear) shrinks to ‖Δφ‖² ≈ 1."""
    o = MetraObjective(MetraSpec(2, hidden=(), lr=3e-2, dual_lam=1.0), 2)
    st = identity_phi(o.init(jax.random.PRNGKey(0)), 2)
    b = batch(np.zeros((2, 2)), 2 * np.eye(2), [0, 1])
    step = jax.jit(lambda s: o.update(s, b, None))
    for _ in range(2000):
        st, m = step(st)
    assert 0.8 < float(m["phi_dist_sq"]) < 1.1, m
    assert float(m["metra_reward"]) > 0.5, m


# --- LSD --------------------------------------------------------------------------------------
def test_lsd_phi_has_spectral_norm_at_most_one_per_layer():
    o = MetraObjective(MetraSpec(4, constraint="spectral", hidden=(32, 32), lr=1e-2), 3)
    st = o.init(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    step = jax.jit(lambda s, k: o.update(s, batch(jax.random.normal(k, (64, 3)),
                                                  jax.random.normal(jax.random.fold_in(k, 1), (64, 3)),
                                                  jax.random.randint(k, (64,), 0, 4)), None))
    raw = [float(np.linalg.norm(np.asarray(l["w"]), 2)) for l in st.phi]
    for i in range(200):  # the kernels move; the stored singular vectors track them
        st, m = step(st, jax.random.fold_in(key, i))
        if i in (0, 199):
            norms = [float(np.linalg.norm(np.asarray(w), 2)) for w in o.normalised_kernels(st)]
            assert max(norms) <= 1.0 + 1e-3, (i, norms)
            assert min(norms) >= 0.99, (i, norms)  # normalised to 1, not merely shrunk
    assert max(raw) > 1.2  # (the raw kernels are not 1-Lipschitz to begin with)
    assert "dual_lambda" not in m  # no dual variable


# --- DADS -------------------------------------------------------------------------------------
def test_dads_reward_on_hand_built_log_likelihoods():
    L = 4
    lq = jnp.array([0.0, 0.0, 0.0])
    alt = jnp.array([[0.0] * L,  # q ignores the skill: r = log 5 − log 5 = 0
                     [-1e9] * L,  # Δ impossible under every alternative: r = log(L + 1)
                     [-np.log(2.0)] * L])  # each alternative half as likely: log 5 − log(1 + 2)
    np.testing.assert_allclose(dads_reward(lq, alt), [0.0, np.log(5.0), np.log(5.0) - np.log(3.0)], rtol=1e-6)
    # the Gaussian's log-density with unit std, summed over dims
    np.testing.assert_allclose(gaussian_log_q(jnp.array([1.0, 0.0]), jnp.zeros(2), 1.0),
                               -0.5 - np.log(2 * np.pi), rtol=1e-6)


def test_dads_reward_through_the_model_where_the_answer_is_known():
    """A one-layer model μ(s, z) = onehot(z) (2 skills, 2-D states, unit running statistics):
    a move of (1, 0) is skill 0's mean, so log q(Δ|z=0) − log q(Δ|z=1) = 1, and with L
    alternatives all drawn from the two skills the reward is log(L+1) − log(1 + n0 + n1 e^{−1})."""
    o = DadsObjective(DadsSpec(2, hidden=(), alternatives=8), 2)
    st = o.init(jax.random.PRNGKey(0))
    w = jnp.concatenate([jnp.zeros((2, 2)), jnp.eye(2)], 0)  # inputs [s, onehot(z)] → μ = onehot(z)
    st = st.replace(params=[{"w": w, "b": jnp.zeros(2)}])
    b = batch(np.zeros((1, 2)), [[1.0, 0.0]], [0])
    key = jax.random.PRNGKey(3)
    alt = np.asarray(jax.random.randint(key, (1, 8), 0, 2))[0]  # the alternatives `reward` draws
    n0, n1 = int((alt == 0).sum()), int((alt == 1).sum())
    want = np.log(9.0) - np.log(1 + n0 + n1 * np.exp(-1.0))
    np.testing.assert_allclose(o.reward(st, b, key), [want], rtol=1e-5)
    # a model that ignores z pays 0
    st0 = st.replace(params=[{"w": jnp.zeros((4, 2)), "b": jnp.ones(2)}])
    np.testing.assert_allclose(o.reward(st0, b, key), [0.0], atol=1e-6)


def test_dads_model_learns_the_skills_dynamics():
    """Skill k moves by e_k: after training, the reward is near its ceiling and the accuracy
    perfect. With 2 skills about half of the L = 16 alternatives are the skill itself (each
    adds 1 inside the log), so the reward tops out near log 17 − log 9, not log 17."""
    o = DadsObjective(DadsSpec(2, hidden=(32,), lr=1e-2, alternatives=16), 2)
    st = o.init(jax.random.PRNGKey(0))

    def mk(k):
        s = jax.random.normal(k, (128, 2))
        z = jax.random.randint(jax.random.fold_in(k, 1), (128,), 0, 2)
        return batch(s, s + jax.nn.one_hot(z, 2) + 0.05 * jax.random.normal(jax.random.fold_in(k, 2), (128, 2)), z)

    step = jax.jit(lambda s, k: o.reward_and_update(s, mk(k), k))
    for i in range(300):
        r, st, m = step(st, jax.random.PRNGKey(i))
    assert float(jnp.mean(r)) > 0.8 * np.log(17.0 / 9.0), float(jnp.mean(r))
    # eval: one rollout per skill of 5 moves along its axis
    obs = jnp.stack([jnp.cumsum(jnp.tile(jnp.eye(2)[k], (6, 1)), 0) for k in range(2)])
    acc = o.eval_accuracy(st, obs, jnp.arange(2), jnp.ones((2, 6), bool))
    np.testing.assert_array_equal(acc, [1.0, 1.0])


# --- the command line ---------------------------------------------------------------------------
TINY = ["--env", "maze_square_bottleneck", "--total-steps", "480", "--num-envs", "8", "--log-every", "240",
        "--hidden", "16", "--disc-hidden", "16", "--batch-size", "16", "--min-replay", "64",
        "--buffer-size", "1000", "--num-skills", "4", "--utd", "0.125", "--quiet"]


@pytest.mark.parametrize("algo,key", [("metra", "dual_lambda"), ("lsd", "phi_sigma_max"), ("dads", "dyn_loss")])
def test_each_new_algo_runs_end_to_end_from_the_command_line(algo, key, tmp_path):
    d = str(tmp_path / "run")
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run([sys.executable, "-m", "experiments.run", "--algo", algo, *TINY, "--run-dir", d],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = [json.loads(l) for l in open(os.path.join(d, "metrics.jsonl"))]
    assert rows and all(np.isfinite(row[key]) for row in rows), rows
    ev = json.load(open(os.path.join(d, "eval.json")))
    assert 0.0 <= ev["frac_outside_start_room"] <= 1.0 and len(ev["disc_acc"]) == 4
    if algo == "lsd":  # the objective's state (φ, the singular vectors, Adam) checkpoints and resumes
        r = subprocess.run([sys.executable, "-m", "experiments.run", "--resume", d, "--total-steps", "720",
                            "--quiet"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        more = [json.loads(l) for l in open(os.path.join(d, "metrics.jsonl"))]
        assert len(more) > len(rows) and all(np.isfinite(row[key]) for row in more)


def test_the_new_algos_refuse_the_option_switches_in_one_line():
    from jaxskills.train.config import make_config, validate

    with pytest.raises(ValueError) as e:
        validate(make_config("demo", "maze_square_bottleneck", algo="metra", prior="learned"))
    assert str(e.value) == ("--algo metra takes none of the option switches (one skill an episode, no "
                            "discriminator q); got --prior")


# --- continuous skills ------------------------------------------------------------------------
def test_continuous_skills_are_unit_vectors_and_the_eval_set_starts_with_the_compass():
    from jaxskills.objectives.metra import fixed_skill_set

    o = MetraObjective(MetraSpec(10, skills="continuous", skill_dim=2, hidden=(8,)), 3)
    st = o.init(jax.random.PRNGKey(0))
    z = o.sample_option(st, jax.random.PRNGKey(1), jnp.zeros((64, 3)))
    assert z.shape == (64, 2)
    np.testing.assert_allclose(np.linalg.norm(z, axis=-1), 1.0, rtol=1e-5)
    assert o.policy_input(jnp.zeros((64, 3)), z, jnp.zeros(64, jnp.int32)).shape == (64, 5) == (64, o.policy_input_size)
    ev = np.asarray(o.eval_skills(2))
    assert ev.shape == (20, 2)
    np.testing.assert_allclose(ev[:3], [[1, 0], [np.sqrt(.5), np.sqrt(.5)], [0, 1]], atol=1e-6)
    np.testing.assert_array_equal(ev[:10], ev[10:])  # the same set each episode
    np.testing.assert_allclose(np.linalg.norm(fixed_skill_set(5, 4), axis=-1), 1.0, rtol=1e-5)
    # the reward reads z itself: φ = identity, a move of z pays |z|² = 1
    st = st.replace(phi=[{"w": jnp.eye(3)[:, :2], "b": jnp.zeros(2)}])
    s = jnp.zeros((2, 3))
    b = batch(s, jnp.concatenate([ev[:2], jnp.zeros((2, 1))], 1), [0, 0]).replace(z=jnp.asarray(ev[:2]))
    np.testing.assert_allclose(o.reward(st, b), [1.0, 1.0], rtol=1e-5)


def test_continuous_metra_runs_end_to_end_and_the_others_refuse_it(tmp_path):
    from jaxskills.train.config import make_config, validate

    d = str(tmp_path / "run")
    env = dict(os.environ, PYTHONPATH=ROOT)
    r = subprocess.run([sys.executable, "-m", "experiments.run", "--algo", "metra", *TINY, "--skills", "continuous",
                        "--skill-dim", "2", "--run-dir", d], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    ev = json.load(open(os.path.join(d, "eval.json")))
    assert len(ev["disc_acc"]) == 4 and 0.0 <= ev["frac_outside_start_room"] <= 1.0
    for algo in ("diayn", "valor", "vic"):
        with pytest.raises(ValueError) as e:
            validate(make_config("demo", "maze_square_bottleneck", algo=algo, skills="continuous"))
        assert str(e.value) == (f"--skills continuous: --algo {algo} takes discrete skills only "
                                "(continuous: metra, lsd, dads)")
    validate(make_config("demo", "maze_square_bottleneck", algo="dads", skills="continuous", skill_dim=3))
    with pytest.raises(ValueError, match="^--skill-dim 3 needs --skills continuous"):
        validate(make_config("demo", "maze_square_bottleneck", algo="metra", skill_dim=3))
