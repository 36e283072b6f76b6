"""Core trainer (issue 2): formulas, buffer, episode boundaries, learning, determinism, validation."""
import dataclasses
from functools import partial
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxskills.envs import make_env
from jaxskills.objectives.diayn import DIAYN, DIAYNConfig
from jaxskills.rl import replay
from jaxskills.rl.networks import tanh_gaussian
from jaxskills.rl.sac import SAC, Batch, SACConfig
from jaxskills.train.config import validate
from jaxskills.train.loop import train
from jaxskills.train.trainer import Trainer
from tests.conftest import tiny


# --- formulas -----------------------------------------------------------------------------
def test_diayn_reward_is_log_q_minus_log_p():
    K, obs = 5, 3
    d = DIAYN(DIAYNConfig(num_skills=K, hidden=(8,)), obs)
    st = d.init(jax.random.PRNGKey(0))
    x = jax.random.normal(jax.random.PRNGKey(1), (6, obs))
    z = jnp.array([0, 1, 2, 3, 4, 0])
    # by hand: relu MLP then log-softmax, in numpy float64
    p = jax.tree.map(np.asarray, st.params)["params"]
    h = np.maximum(np.asarray(x, np.float64) @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"], 0)
    logits = h @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"]
    logq = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    want = logq[np.arange(6), np.asarray(z)] + np.log(K)

    class B:  # only the fields the reward reads
        next_obs, obs = x, x * 0 + 100.0  # the reward must use s_{t+1}, not s_t

    B.z = z
    np.testing.assert_allclose(d.reward(st, B), want, rtol=1e-5, atol=1e-5)
    d2 = DIAYN(DIAYNConfig(num_skills=K, hidden=(8,), add_log_p=False), obs)
    np.testing.assert_allclose(d2.reward(st, B), want - np.log(K), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("prior", ["uniform", "learned"])
def test_diayn_shared_forward_pass_equals_reward_then_update(prior):
    """The trainer's fused `reward_and_update` (one discriminator forward) gives the same r_I,
    new parameters and metrics as `reward` followed by `update` (DIAYN; the proposal's learned prior)."""
    from jaxskills.objectives.base import Objective, Transition
    from jaxskills.objectives.options import OptionObjective, OptionSpec

    K, obs, n = 4, 3, 16
    d = OptionObjective(OptionSpec(K, prior=prior, hidden=(8,), batch_size=8, end_buffer_size=32), obs)
    st = d.init(jax.random.PRNGKey(0))
    x = jax.random.normal(jax.random.PRNGKey(1), (n, obs))
    f = jnp.zeros(n, bool)
    b = Transition(x * 0, jnp.zeros((n, 2)), x, jnp.arange(n) % K, x * 0.5, jnp.ones(n, jnp.int32),
                   jnp.zeros(n), f, f, jnp.arange(n) % 3 == 0, ())
    st = d.observe(st, b)  # option-end rows for the learned prior
    r1, s1, m1 = d.reward_and_update(st, b, jax.random.PRNGKey(2))
    r2, s2, m2 = Objective.reward_and_update(d, st, b, jax.random.PRNGKey(2))
    np.testing.assert_allclose(r1, r2, rtol=1e-6, atol=1e-6)
    for a, c in zip(jax.tree.leaves(s1), jax.tree.leaves(s2)):
        np.testing.assert_allclose(a, c, rtol=1e-6, atol=1e-6)
    assert set(m1) == set(m2)
    for k in m1:
        np.testing.assert_allclose(m1[k], m2[k], rtol=1e-5, atol=1e-6, err_msg=k)
    assert not all(bool(jnp.all(a == c)) for a, c in zip(jax.tree.leaves(s1), jax.tree.leaves(st)))  # it stepped


def test_critic_target_cuts_bootstrap_only_where_masked():
    sac = SAC(SACConfig(hidden=(8,), gamma=0.9), 3, 2)
    st = sac.init(jax.random.PRNGKey(0))
    o = jax.random.normal(jax.random.PRNGKey(1), (4, 3))
    a = jnp.zeros((4, 2))
    r = jnp.ones(4)
    noise = jax.random.normal(jax.random.PRNGKey(2), (4, 2))
    l1 = sac.critic_loss(st.q, st, Batch(o, a, r, jnp.zeros(4), o), noise)[0]
    # with mask 0 the target is exactly r: loss = mean((q - r)^2) over both heads / 2 ... by hand:
    q1, q2 = sac.q_net.apply(st.q, o, a)
    want = 0.5 * (jnp.mean((q1 - 1) ** 2) + jnp.mean((q2 - 1) ** 2))
    np.testing.assert_allclose(l1, want, rtol=1e-6)
    l2 = sac.critic_loss(st.q, st, Batch(o, a, r, jnp.ones(4), o), noise)[0]
    assert abs(float(l2) - float(l1)) > 1e-6  # bootstrapping changes the target


@pytest.mark.parametrize("one_pass", [True, False])
def test_sac_update_equals_an_adam_step_on_each_loss(one_pass):
    """`update` (GPU: one forward/backward pass with a 6-member critic ensemble; CPU: the losses
    one by one) = an Adam step on each of critic_loss, actor_loss and alpha_loss at the pre-step
    parameters, then Polyak."""
    B, obs, act = 16, 5, 2
    sac = SAC(SACConfig(hidden=(16, 16), auto_alpha=True, tau=0.1), obs, act, one_pass=one_pass)
    st = sac.init(jax.random.PRNGKey(0))
    st = st.replace(q_target=jax.tree.map(lambda x: 0.5 * x + 0.01, st.q))  # target ≠ online
    k = jax.random.split(jax.random.PRNGKey(1), 5)
    b = Batch(jax.random.normal(k[0], (B, obs)), jnp.tanh(jax.random.normal(k[1], (B, act))),
              jax.random.normal(k[2], (B,)), (jnp.arange(B) % 3 != 0).astype(jnp.float32),
              jax.random.normal(k[3], (B, obs)))
    key = jax.random.PRNGKey(7)
    noise = jax.random.normal(key, (2 * B, act))  # what `update` draws: [s half; s' half]
    step = lambda g, opt, p: optax.apply_updates(p, sac.opt.update(g, opt, p)[0])
    grad = lambda f, p, n: jax.grad(lambda x: f(x, st, b, n)[0])(p)
    q_want = step(grad(sac.critic_loss, st.q, noise[B:]), st.q_opt, st.q)
    pi_want = step(grad(sac.actor_loss, st.policy, noise[:B]), st.policy_opt, st.policy)
    logp = tanh_gaussian(noise[:B], *sac.policy_net.apply(st.policy, b.obs))[1]
    g_a = jax.grad(sac.alpha_loss)(st.log_alpha, jnp.mean(logp))
    la_want = optax.apply_updates(st.log_alpha, sac.alpha_opt.update(g_a, st.alpha_opt, st.log_alpha)[0])
    new, m = jax.jit(sac.update)(st, b, key)
    close = lambda x, y: [np.testing.assert_allclose(a, c, rtol=2e-5, atol=2e-6)
                          for a, c in zip(jax.tree.leaves(x), jax.tree.leaves(y))]
    close(new.q, q_want)
    close(new.policy, pi_want)
    close(new.q_target, jax.tree.map(lambda t, s: 0.9 * t + 0.1 * s, st.q_target, q_want))
    np.testing.assert_allclose(new.log_alpha, la_want, rtol=1e-6)
    np.testing.assert_allclose(m["q_loss"], sac.critic_loss(st.q, st, b, noise[B:])[0], rtol=1e-5)
    np.testing.assert_allclose(m["pi_loss"], sac.actor_loss(st.policy, st, b, noise[:B])[0], rtol=1e-5)
    assert not np.allclose(jax.tree.leaves(new.q)[0], jax.tree.leaves(st.q)[0])  # it stepped


# --- ring buffer --------------------------------------------------------------------------
@pytest.mark.parametrize("flat", [False, True])
def test_ring_buffer_wraps_keeping_newest_and_samples_written_rows(flat):
    buf = replay.init({"x": jnp.zeros(()), "y": jnp.zeros(2), "k": jnp.zeros((), jnp.int32)}, 10, flat=flat)
    rows = lambda a, b: {"x": jnp.arange(a, b, dtype=jnp.float32), "y": jnp.zeros((b - a, 2)),
                         "k": jnp.arange(a, b, dtype=jnp.int32) * 3}
    buf = replay.insert(buf, rows(0, 4))
    s = replay.sample(buf, jax.random.PRNGKey(0), 500)["x"]
    assert set(np.unique(s).tolist()) == {0.0, 1.0, 2.0, 3.0}  # only written rows
    for a in range(4, 24, 4):
        buf = replay.insert(buf, rows(a, a + 4))
    assert int(buf.size) == 10 and int(buf.pos) == 24 % 10
    stored = np.asarray(replay._unpack(buf.layout, buf.data)["x"] if flat else buf.data["x"])
    assert sorted(stored.tolist()) == list(range(14, 24))  # the newest 10
    smp = replay.sample(buf, jax.random.PRNGKey(1), 2000)
    s = smp["x"]
    assert set(np.unique(s).tolist()) == set(float(v) for v in range(14, 24))
    # every field comes back with its own shape and dtype, rows intact
    assert smp["k"].dtype == jnp.int32 and smp["y"].shape == (2000, 2)
    np.testing.assert_array_equal(np.asarray(smp["k"]), np.asarray(s).astype(np.int32) * 3)


# --- episode boundaries -------------------------------------------------------------------
def test_vecenv_keeps_true_last_obs_and_separates_termination_from_truncation():
    venv = make_env("test_counter", episode_length=3, num_envs=2)  # truncates at t=3
    vs = venv.reset(jax.random.PRNGKey(0))
    step = jax.jit(venv.step)
    outs = []
    for i in range(4):
        vs, out = step(vs, jnp.zeros((2, 1)), jax.random.PRNGKey(i))
        outs.append((out, vs))
    out, vs3 = outs[2]
    assert bool(out.truncated.all()) and not bool(out.terminated.any())
    np.testing.assert_array_equal(out.next_obs[:, 0], [3.0, 3.0])  # true s_T, not the reset obs
    np.testing.assert_array_equal(vs3.env.obs[:, 1], [1.0, 1.0])  # the env itself was reset
    venv = make_env("test_counter", episode_length=10, num_envs=2)  # terminates at t=4
    vs = venv.reset(jax.random.PRNGKey(0))
    for i in range(4):
        vs, out = jax.jit(venv.step)(vs, jnp.zeros((2, 1)), jax.random.PRNGKey(i))
    assert bool(out.terminated.all()) and not bool(out.truncated.any())
    np.testing.assert_array_equal(out.next_obs[:, 0], [4.0, 4.0])


def test_vecenv_reset_by_select_equals_the_reset_cond():
    """`reset_always` (compute the reset every step and select it where done: no cond) steps
    exactly as the batch-level reset cond, through truncations (every 3rd step)."""
    runs = []
    for always in (False, True):
        venv = make_env("mountain_car", episode_length=3, num_envs=3)
        venv.reset_always = always
        vs, step, seen = venv.reset(jax.random.PRNGKey(0)), jax.jit(venv.step), []
        for i in range(7):
            a = jax.random.uniform(jax.random.PRNGKey(100 + i), (3, venv.action_size), minval=-1, maxval=1)
            vs, out = step(vs, a, jax.random.PRNGKey(i))
            seen.append((vs, out))
        runs.append(seen)
    for x, y in zip(jax.tree.leaves(runs[0]), jax.tree.leaves(runs[1])):
        np.testing.assert_array_equal(x, y)
    assert bool(runs[1][2][1].truncated.all())  # a reset happened in the window


def test_trainer_transitions_resample_z_at_every_reset_and_mask_bootstrap():
    cfg = tiny(env="test_counter", num_envs=256, num_skills=50, episode_length=6)  # term at t=4
    tr = Trainer(cfg)
    ts = tr.init()
    step = jax.jit(lambda ts, k: tr._env_step(ts, k))
    z_before = ts.opt.z
    for i in range(4):
        env, opt, t, out = step(ts, jax.random.PRNGKey(i))
        ts = ts.replace(env=env, opt=opt)
        if i < 3:
            assert not bool(out.done.any())
            np.testing.assert_array_equal(opt.z, z_before)  # z held within the episode
    assert bool(t.terminated.all())
    np.testing.assert_array_equal(t.next_obs[:, 0], 4.0)  # the stored s' is the true last obs
    np.testing.assert_array_equal(opt.s0[:, 1], 1.0)  # the new option starts at the reset obs
    np.testing.assert_array_equal(opt.t, 0)
    assert float(jnp.mean(opt.z != z_before)) > 0.8  # resampled after early termination
    mask = tr.objective.bootstrap_mask(t)
    np.testing.assert_array_equal(mask, 0.0)  # termination: no bootstrap
    trunc = t.replace(terminated=jnp.zeros_like(t.terminated), truncated=jnp.ones_like(t.truncated))
    np.testing.assert_array_equal(tr.objective.bootstrap_mask(trunc), 1.0)  # truncation: bootstrap


# --- learning -----------------------------------------------------------------------------
def _eval_return(tr, ts):
    """Deterministic return of the skill SAC trains (--fixed-skill); the others are never used."""
    return float(np.asarray(tr.evaluate(ts)["return"])[tr.cfg.fixed_skill])


def test_sac_alone_learns_extrinsic_reward():
    cfg = tiny(algo="sac", env="test_point_goal", num_envs=8, total_steps=6000, utd=0.5,
               batch_size=128, log_every=2000, hidden=(64, 64), num_skills=2, alpha=0.02)
    tr = Trainer(cfg)
    random_return = _eval_return(tr, tr.init())  # untrained deterministic policy
    # a uniformly random policy on this task, for the threshold
    venv = make_env("test_point_goal", num_envs=64, episode_length=30)
    vs = venv.reset(jax.random.PRNGKey(0))
    tot = 0.0
    for i in range(30):
        a = jax.random.uniform(jax.random.PRNGKey(100 + i), (64, 2), minval=-1, maxval=1)
        vs, out = venv.step(vs, a, jax.random.PRNGKey(i))
        tot += float(out.reward.mean())
    _, ts, rows, ev = train(cfg, quiet=True, trainer=tr)
    learned = float(ev["return"][cfg.fixed_skill])
    # optimum ≈ −13 (reach (1,1) in ~14 steps); random ≈ −42
    assert learned > max(random_return, tot) + 15, (learned, random_return, tot)


def test_diayn_discriminator_beats_chance():
    cfg = tiny(env="test_point_goal", num_envs=16, num_skills=4, total_steps=12000, utd=0.25,
               batch_size=128, log_every=4000, hidden=(64, 64), disc_hidden=(64, 64))
    _, ts, rows, ev = train(cfg, quiet=True)
    assert rows[-1]["disc_acc"] > 0.6, rows[-1]  # chance = 0.25
    assert float(np.mean(ev["disc_acc"])) > 0.6, ev["disc_acc"]


def test_same_seed_same_metrics():
    cfg = tiny(total_steps=800, log_every=400)
    tr = Trainer(cfg)
    r1 = train(cfg, quiet=True, trainer=tr, evaluate=False)[2]
    r2 = train(cfg, quiet=True, evaluate=False)[2]  # a fresh trainer and compilation
    strip = lambda rows: [{k: v for k, v in r.items() if "per_sec" not in k and k != "time"} for r in rows]
    assert strip(r1) == strip(r2)
    r3 = train(tiny(total_steps=800, log_every=400, seed=1), quiet=True, trainer=tr, evaluate=False)[2]
    assert strip(r3) != strip(r1)


# --- validation ---------------------------------------------------------------------------
@pytest.mark.parametrize("kw,flag", [
    (dict(env="nope"), "unknown env 'nope'"),
    (dict(num_skills=1), "--num-skills must be >= 2"),
    (dict(num_envs=0), "--num-envs must be >= 1"),
    (dict(batch_size=5000, buffer_size=4000), "--batch-size (5000) must be <= --buffer-size (4000)"),
    (dict(min_replay=1000, total_steps=800), "--min-replay (1000) must be <= --total-steps (800)"),
])
def test_bad_inputs_fail_in_validation(kw, flag):
    with pytest.raises(ValueError) as e:
        validate(tiny(**kw))
    assert flag in str(e.value)


def test_cli_bad_input_is_one_line_before_compilation(tmp_path):
    r = subprocess.run([sys.executable, "-m", "experiments.diayn_halfcheetah", "--num-skills", "1",
                        "--num-envs", "0", "--run-dir", str(tmp_path / "r"), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    errs = [l for l in r.stderr.splitlines() if l.startswith("error:")]
    assert len(errs) == 2 and any("--num-skills" in e for e in errs) and any("--num-envs" in e for e in errs), r.stderr
    assert "compiled" not in r.stderr and not (tmp_path / "r").exists()


def test_a_flag_argparse_rejects_is_one_line(capsys):
    from experiments.common import main

    for argv in (["--hidden", "abc"], ["--no-such-flag"]):
        with pytest.raises(SystemExit) as e:
            main(argv, env="halfcheetah")
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1 and err[0].startswith("error: "), err


def test_an_env_that_cannot_interleave_is_a_config_error_before_the_run_dir(tmp_path):
    """--interleave where the env has no physics substeps: one ConfigError (the CLI's one-line
    exit 2), raised before the run dir is made."""
    from jaxskills.train.loop import ConfigError

    with pytest.raises(ConfigError, match="--interleave can.t run here: test_point_goal"):
        train(tiny(env="test_point_goal", overlap=True, interleave=True), str(tmp_path / "r"), quiet=True)
    assert not (tmp_path / "r").exists()


def test_trainer_one_pass_sac_equals_separate_losses_over_a_chunk():
    """The GPU's one-pass SAC update inside the fused trainer step (with 2 vmapped seeds) follows
    the CPU's loss-by-loss path: same parameters after a chunk, to float tolerance."""
    cfg = tiny(env="test_point_goal", num_seeds=2)
    out = {}
    for one in (True, False):
        tr = Trainer(cfg)
        tr.sac.one_pass = one
        ts = tr.init_state()
        ts, m = tr.train_chunk_fn()(ts)
        assert bool(jnp.all(m["finite"]))
        out[one] = ts.sac
    for a, c in zip(jax.tree.leaves(out[True]), jax.tree.leaves(out[False])):
        np.testing.assert_allclose(a, c, rtol=1e-3, atol=1e-4)
    assert not np.allclose(jax.tree.leaves(out[True].q)[0][0], jax.tree.leaves(out[True].q)[0][1])  # seeds differ


def test_updates_sample_one_batch_at_a_time_past_the_presample_budget():
    """Where an iteration's U batches would exceed `presample_floats`, each update samples its
    own batch (and SAC draws its own noise): the run still learns its discriminator's batch."""
    tr = Trainer(tiny(env="test_point_goal", utd=0.375))  # U = 3 updates per iteration
    tr.presample_floats = 0
    ts, m = tr.chunk(tr.init())
    assert bool(m["finite"]) and float(m["updates"]) > 0 and np.isfinite(float(m["q_loss"]))
    block = f"[{tr.updates_per_iter},{tr.cfg.batch_size},"  # an iteration's presampled batches
    assert block not in str(jax.make_jaxpr(tr._chunk)(tr.init())).replace(" ", "")
    tr = Trainer(tr.cfg)  # (a fresh one: jax caches the trace of a bound method)
    assert block in str(jax.make_jaxpr(tr._chunk)(tr.init())).replace(" ", "")


def test_updates_presample_in_blocks_where_all_would_not_fit():
    """Past `presample_floats`, an iteration's U = 4 updates draw their batches in blocks (the
    largest divisor of U that fits: 2 here), in a loop over blocks; the run trains."""
    tr = Trainer(tiny(env="test_point_goal", utd=0.5))  # U = 4 updates per iteration
    assert tr.updates_per_iter == 4
    buf = tr.init().buffer
    tr.presample_floats = 3 * tr._floats_per_update(buf)
    assert tr._update_block(buf) == 2
    B, W = tr.cfg.batch_size, buf.data.shape[-1]  # a presampled block: [updates, B, row width]
    jaxpr = str(jax.make_jaxpr(tr._chunk)(tr.init())).replace(" ", "")
    assert f"[2,{B},{W}]" in jaxpr and f"[4,{B},{W}]" not in jaxpr
    ts, m = tr.chunk(tr.init())
    assert bool(m["finite"]) and float(m["updates"]) > 0 and np.isfinite(float(m["q_loss"]))
    tr.presample_floats = tr._floats_per_update(buf) - 1
    assert tr._update_block(buf) == 0


def test_unrolled_update_loop_matches():
    """`Trainer.update_unroll` (updates per trip of the update scan, a GPU benchmark knob) changes
    the compiled loop, not the numbers."""
    out = []
    for unroll in (1, 2):
        tr = Trainer(tiny(env="test_point_goal", utd=0.625))  # 5 updates per iteration: 4 scanned
        tr.update_unroll = unroll
        assert ("unroll=2" in str(jax.make_jaxpr(tr._chunk)(tr.init()))) == (unroll == 2)  # the knob acts
        ts, _ = tr.chunk(tr.init())
        out.append(ts.sac)
    for a, c in zip(jax.tree.leaves(out[0]), jax.tree.leaves(out[1])):
        np.testing.assert_allclose(a, c, rtol=1e-4, atol=1e-5)


def test_update_loop_unrolls_by_default_only_off_the_cpu(monkeypatch):
    """The update loop runs 2 updates per trip on a GPU (batch 11: +5 %), 1 on the CPU; SAC's
    losses one by one on both (batch 14: +9 to +28 % on a GPU under CONCURRENT)."""
    cfg = tiny(env="test_point_goal", utd=0.625)
    assert Trainer(cfg).update_unroll == 1
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    tr = Trainer(cfg)
    assert tr.update_unroll == 2 and not tr.sac.one_pass and tr.sac.flat
    # --sac-pass picks SAC's path whatever the backend
    assert Trainer(dataclasses.replace(cfg, sac_pass="one")).sac.one_pass
    monkeypatch.undo()
    assert Trainer(dataclasses.replace(cfg, sac_pass="one")).sac.one_pass and not Trainer(cfg).sac.one_pass
    assert not Trainer(dataclasses.replace(cfg, sac_pass="separate")).sac.one_pass
    with pytest.raises(ValueError, match="--sac-pass: unknown 'both'"):
        Trainer(dataclasses.replace(cfg, sac_pass="both"))


def test_flat_parameters_train_like_the_per_leaf_layout():
    """`Trainer.set_flat_params` stores the policy, the twin critic (and its target) and the
    discriminator as one vector each: the state holds vectors, and a chunk (2 vmapped seeds)
    ends with the same networks as the per-leaf layout, unravelled."""
    cfg = tiny(env="test_point_goal", num_seeds=2)
    out = {}
    for flat in (True, False):
        tr = Trainer(cfg)
        tr.sac.one_pass = False  # (the one pass with flat parameters: the next test)
        tr.set_flat_params(flat)
        ts = tr.init_state()
        assert (ts.sac.policy.__class__.__name__ != "dict") == flat
        ts, m = tr.train_chunk_fn()(ts)
        assert bool(jnp.all(m["finite"])) and float(m["updates"][0]) > 0
        if flat:
            assert ts.sac.q.ndim == ts.obj.disc.params.ndim == 2  # [seeds, size]
        d = tr.objective.disc
        out[flat] = (jax.vmap(tr.sac.pi)(ts.sac.policy), jax.vmap(tr.sac.qp)(ts.sac.q),
                     jax.vmap(tr.sac.qp)(ts.sac.q_target), jax.vmap(d.tree)(ts.obj.disc.params))
    assert jax.tree.structure(out[True]) == jax.tree.structure(out[False])
    for a, c in zip(jax.tree.leaves(out[True]), jax.tree.leaves(out[False])):
        np.testing.assert_allclose(a, c, rtol=1e-3, atol=1e-4)


def test_discriminator_in_the_critic_ensemble_trains_like_its_own_step():
    """SAC's one pass with DIAYN's discriminator as a 7th critic-ensemble member (`join_disc`,
    `--sac-pass one`, with flat parameters as on a GPU) ends a chunk (2 vmapped seeds) with the networks and
    metrics of the discriminator's own step in the per-leaf layout (the two layouts alone train
    alike: the test above); the joined program has no separate q(z|s) matmul."""
    cfg = tiny(env="test_point_goal", num_seeds=2)
    out = {}
    for join, flat in ((True, True), (False, False)):
        tr = Trainer(cfg)
        tr.sac.one_pass, tr.join_disc = True, join
        tr.set_flat_params(flat)
        b = replay.sample(tr.init().buffer, jax.random.PRNGKey(0), cfg.batch_size)
        assert (tr.objective.critic_head(tr.init().obj, b, cfg.hidden) is not None)
        ts = tr.init_state()
        ts, m = tr.train_chunk_fn()(ts)
        assert bool(jnp.all(m["finite"])) and float(m["updates"][0]) > 0
        d = tr.objective.disc
        out[join, flat] = ((jax.vmap(tr.sac.pi)(ts.sac.policy), jax.vmap(tr.sac.qp)(ts.sac.q),
                            jax.vmap(d.tree)(ts.obj.disc.params)), m)
    ref = out[False, False]
    for key in ((True, True),):
        for a, c in zip(jax.tree.leaves(out[key][0]), jax.tree.leaves(ref[0])):
            np.testing.assert_allclose(a, c, rtol=1e-3, atol=1e-4)
        for k in ("disc_loss", "disc_acc", "mi_bits", "reward_intrinsic", "q_loss", "pi_loss"):
            np.testing.assert_allclose(out[key][1][k], ref[1][k], rtol=1e-3, atol=1e-4, err_msg=k)
    tr = Trainer(tiny(env="test_point_goal"))
    tr.sac.one_pass = True
    jaxpr = str(jax.make_jaxpr(tr._update)((tr.init().sac, tr.init().obj, tr.init().buffer),
                                           (jax.random.PRNGKey(0), None, (None, None), None)))
    assert "7,32,32" in jaxpr.replace(" ", "")  # the joined 7-member hidden layer


def test_flat_params_default_follows_the_backend_and_is_recorded(tmp_path):
    """--flat-params defaults to the backend (off on this CPU) and config.json records the
    concrete value; a config.json from before the field reads back as per-leaf; a SAC state in
    one layout converts to the other (a skill run reused with another --flat-params)."""
    import json

    from jaxskills.train.config import resolve_auto
    from jaxskills.train.loop import load_config

    cfg = tiny(env="test_point_goal", total_steps=400)
    assert cfg.flat_params is None and resolve_auto(cfg).flat_params is False
    assert Trainer(cfg).sac.flat is False
    train(cfg, run_dir=str(tmp_path / "r"), quiet=True, evaluate=False)
    d = json.load(open(tmp_path / "r" / "config.json"))
    assert d["flat_params"] is False
    d.pop("flat_params")
    (tmp_path / "old").mkdir()
    json.dump(d, open(tmp_path / "old" / "config.json", "w"))
    assert load_config(str(tmp_path / "old")).flat_params is False
    tree = Trainer(cfg)
    flat = Trainer(cfg)
    flat.set_flat_params(True)
    st = tree.sac.init(jax.random.PRNGKey(0))
    st_flat = flat.sac.in_layout(st)
    assert st_flat.policy.ndim == 1 and st_flat.q_target.ndim == 1
    back = tree.sac.in_layout(st_flat)
    for a, c in zip(jax.tree.leaves((back.policy, back.q)), jax.tree.leaves((st.policy, st.q))):
        np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize("algo", ["vic", "valor"])
def test_flat_parameters_with_the_gpu_path_for_every_objective(tmp_path, algo):
    """The GPU's defaults (one pass, flat parameters) for the objectives whose discriminator does
    not join the critics: a run trains finite, checkpoints and reads back (report's loader) in
    its flat layout on this CPU."""
    from jaxskills.report import load_run

    kw = {} if algo == "valor" else dict(option_length=10)
    cfg = tiny(algo=algo, env="test_point_goal", flat_params=True, total_steps=400, **kw)
    tr = Trainer(cfg)
    tr.sac.one_pass = True
    assert tr.objective.critic_head(tr.init().obj, replay.sample(tr.init().buffer, jax.random.PRNGKey(0), 8),
                                    cfg.hidden) is None
    _, ts, rows, _ = train(cfg, run_dir=str(tmp_path / "r"), quiet=True, evaluate=False, trainer=tr)
    assert rows[-1]["finite"] and ts.sac.policy.ndim == 1 and ts.obj.disc.params.ndim == 1
    _, tr2, step, ts2, _ = load_run(str(tmp_path / "r"), log=lambda m: None)
    np.testing.assert_array_equal(ts2.sac.policy, ts.sac.policy)


def test_training_runs_the_intervals_past_min_replay_without_the_readiness_cond():
    """With `ready_switch` (the GPU default) the loop runs the logging intervals wholly past
    min_replay with a second program that has no readiness `lax.cond` (`_chunk`'s
    static_ready): it trains exactly as the cond does throughout."""
    cfg = tiny(env="test_point_goal", utd=0.625)  # 2 intervals of 50 iterations; min_replay 64 = 8 iterations
    out = {}
    for switch in (False, True):
        tr = Trainer(cfg)
        tr.ready_switch = switch
        assert tr.ready_from_chunk() == (1 if switch else None)
        _, ts, rows, _ = train(cfg, quiet=True, trainer=tr, evaluate=False)
        assert hasattr(tr, "_chunk_ready") == switch  # the second program ran interval 1
        out[switch] = ts, rows
    (ref, ref_rows), (got, got_rows) = out[False], out[True]
    for a, b in zip(jax.tree.leaves(ref.sac), jax.tree.leaves(got.sac)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert [r["updates"] for r in got_rows] == [r["updates"] for r in ref_rows]
    conds = lambda f: str(jax.make_jaxpr(f)(got)).count("cond[")
    assert conds(partial(tr._chunk, static_ready=True)) == conds(tr._chunk) - 1  # the readiness cond

    def ready(**kw):
        t = Trainer(tiny(env="test_point_goal", **kw))
        t.ready_switch = True
        return t.ready_from_chunk()

    assert ready(min_replay=401) == 1 and ready(min_replay=409) == 2  # first ready iteration 51; 52
    assert ready(utd=0.0625) is None  # an update every 2nd iteration: the cond stays


def test_resume_without_the_buffer_refills_min_replay_before_updating(tmp_path):
    """--no-checkpoint-buffer: the resumed run's buffer is empty, so its updates wait for
    min_replay new rows (not for iteration·num_envs rows, which it no longer has), with the
    readiness cond and with the loop's program without it (`ready_switch`, the GPU default)."""
    cfg = tiny(env="test_point_goal", total_steps=320, log_every=64, min_replay=96)  # 8 iterations an interval
    for switch in (False, True):
        tr = Trainer(cfg)
        tr.ready_switch = switch
        d = str(tmp_path / f"r{switch}")
        run = lambda **kw: train(cfg, run_dir=d, quiet=True, evaluate=False, trainer=tr,
                                 checkpoint_buffer=False, **kw)
        first = [r["updates"] for r in run(stop_after_chunks=3)[2]]
        assert first == [0, 10, 16]  # 2 updates an iteration from iteration 12 (96 rows) on
        _, ts, rows, _ = run(resume=True)
        assert [r["env_steps"] for r in rows] == [256, 320]
        assert [r["updates"] for r in rows] == first[:2], switch  # from 12 iterations after the resume
        assert int(ts.buffer.size) == 128


def test_a_non_finite_observation_makes_the_interval_non_finite():
    """A NaN in the env's state reaches the stored rows: the interval is reported non-finite (so
    the loop stops before logging or checkpointing it) even when no update has sampled it yet."""
    tr = Trainer(tiny(env="test_point_goal", min_replay=1000, total_steps=1200))  # no update in intervals 0 and 1
    ts, m = tr.chunk(tr.init())
    assert bool(m["finite"]) and float(m["updates"]) == 0
    inner = ts.env.env
    bad = ts.replace(env=ts.env.replace(env=inner.replace(obs=inner.obs.at[0, 0].set(jnp.nan))))
    _, m = tr.chunk(bad)
    assert not bool(m["finite"]) and float(m["updates"]) == 0


def test_updates_start_when_a_rounded_down_buffer_is_full():
    """The buffer holds buffer_size rounded down to a multiple of num_envs (100 of 102 rows at 4
    envs): with --min-replay 102 the updates start once it is full, not never."""
    tr = Trainer(tiny(env="test_point_goal", num_envs=4, buffer_size=102, min_replay=102, log_every=100, total_steps=200))
    assert tr.buffer_capacity == 100
    it, ts, updated = jax.jit(tr._iteration), tr.init(), []
    for _ in range(27):
        ts, (_, stats) = it(ts)
        updated.append(bool(stats["updated"]))
    assert updated.index(True) == 24 and all(updated[24:])  # iteration 25: 100 rows


@pytest.mark.parametrize("algo", ["diayn", "vic"])
def test_overlap_updates_see_the_buffer_before_this_steps_rows(algo):
    """--overlap: an iteration's updates sample the buffer (and VIC's option-end rows) as they were
    before its env step, so they do not depend on it (perturbing the env's observation changes
    the new rows but not the updates); without it the new rows are sampled at once. The rows join
    one iteration later, so the first update comes one iteration later."""
    out = {}
    for overlap in (False, True):
        tr = Trainer(tiny(env="test_point_goal", algo=algo, overlap=overlap, utd=0.5, option_length=10))
        it = jax.jit(tr._iteration)
        ts, updated = tr.init(), []
        for _ in range(9):  # min_replay 64 = 8 iterations of 8 envs: past it, either way; options end next (t = 10)
            ts, (_, stats) = it(ts)
            updated.append(bool(stats["updated"]))
        far = ts.replace(env=ts.env.replace(env=ts.env.env.replace(obs=ts.env.env.obs + 50.0)))
        (a, _), (b, _) = it(ts), it(far)
        # what the updates change: SAC and the objective's networks (not the rows it keeps, e.g. VIC's ends)
        nets = lambda t: jax.tree.leaves((t.sac, jax.tree.map(lambda x: None if isinstance(x, replay.ReplayState) else x, t.obj,
                                                               is_leaf=lambda x: isinstance(x, replay.ReplayState))))
        same = [np.allclose(x, y) for x, y in zip(nets(a), nets(b))]
        assert all(same) == overlap, (overlap, same)
        assert not np.allclose(a.buffer.data, b.buffer.data)  # the new rows are inserted either way
        out[overlap] = updated.index(True) + 1  # the first iteration that updates
    assert out == {False: 8, True: 9}
    from jaxskills.train.config import make_config

    assert make_config("fast", "halfcheetah").overlap  # the accelerator preset; the others keep the original order
    assert not make_config("paper", "halfcheetah").overlap and not make_config("demo", "halfcheetah").overlap
    for overlap, first_full_chunk in ((False, 1), (True, 2)):  # min_replay 401: iteration 51 vs 52 of 50 a chunk
        t = Trainer(tiny(env="test_point_goal", algo=algo, overlap=overlap, min_replay=401, option_length=10))
        t.ready_switch = True
        assert t.ready_from_chunk() == first_full_chunk


def test_interleaved_env_substeps_train_like_stepping_the_env_first():
    """--interleave (with --overlap) runs the env's physics substeps inside the update loop,
    one beside every min((U − 1) // n_substeps, interleave_max) updates: the same training as the
    env step first, with the readiness cond (its skip branch steps the physics alone) and without,
    and with fewer updates per substep (the rest after, in the usual loop). To float rounding,
    which training amplifies (a 1e-7 change of the env state grows to 7e-4 in the parameters over
    the next interval), so each check is short."""
    cfg = tiny(env="test_substep_point", overlap=True, utd=1.125)  # U = 9 updates, 4 substeps: 2 per substep
    trs, out, loops = [], [], []
    for inter in (False, True):
        tr = Trainer(dataclasses.replace(cfg, interleave=inter))  # --interleave
        assert tr.interleave_ok() and tr.interleave_env == inter
        ts, _ = tr.chunk(tr.init())  # interval 0: updates from iteration 9 on, under the readiness cond
        trs.append(tr)
        out.append(jax.device_get(ts))
        loops.append(str(jax.make_jaxpr(partial(tr._chunk, static_ready=True))(ts)))
    close = lambda x, y: [np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
                          for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(y))]
    close(out[0], out[1])
    static = []
    for tr in trs:  # without the cond, from the same state
        ts, step = jax.tree.map(jnp.asarray, out[0]), jax.jit(partial(tr._iteration, static_ready=True))
        for _ in range(5):
            ts, _ = step(ts)
        static.append(ts)
    close(static[0], static[1])
    # the U − 1 = 8 updates after the first: one loop of 8, or 4 trips of 2 updates and a substep
    assert "length=8" in loops[0] and "length=8" not in loops[1] and "length=4" in loops[1]
    capped = Trainer(dataclasses.replace(cfg, interleave=True))
    capped.interleave_max = 1  # 4 trips of 1 update and a substep, then the other 4 updates
    assert capped.interleave_per_substep() == 1 and trs[1].interleave_per_substep() == 2
    ts, step = jax.tree.map(jnp.asarray, out[0]), jax.jit(partial(capped._iteration, static_ready=True))
    for _ in range(5):
        ts, _ = step(ts)
    close(static[0], ts)
    assert str(jax.make_jaxpr(partial(capped._chunk, static_ready=True))(ts)).count("length=4") >= 2
    with pytest.raises(ValueError, match="--interleave can't run here: test_point_goal .* has 0 physics substeps"):
        Trainer(tiny(env="test_point_goal", overlap=True, interleave=True))
    with pytest.raises(ValueError, match=r"4 physics substeps need >= 5 updates per iteration .*, here 2 \(num_envs x utd = 8 x 0.25\)$"):
        Trainer(tiny(env="test_substep_point", overlap=True, utd=0.25, interleave=True))
    with pytest.raises(ValueError, match="--interleave needs --overlap"):
        Trainer(tiny(env="test_substep_point", utd=1.125, interleave=True))
    assert not Trainer(tiny(env="test_substep_point", overlap=True, utd=0.25)).interleave_ok()  # 2 updates, 4 substeps
    assert Trainer(tiny(env="test_substep_point", utd=1.125)).interleave_problems() == ["needs --overlap"]
    t = Trainer(tiny(env="test_substep_point", overlap=True, utd=1.125))  # 9 updates, 4 substeps
    assert t.interleave_problems() == []
    t.presample_floats = 1  # batches drawn one by one: the only clause
    assert [w.split(",")[0] for w in t.interleave_problems()] == ["the iteration's 9 batches must be drawn at once"]


def test_interleave_trains_vic_like_the_env_step_first():
    """The `fast` preset interleaves on a GPU for every algorithm: VIC's options, which end and
    chain (s0 <- s_f), see the same env steps with the physics inside the update loop. (VALOR
    too, checked by hand: 2e-6 apart after one interval; its decoder's compile is 65 s of CI.)"""
    out = []
    for inter in (False, True):
        tr = Trainer(tiny(env="test_substep_point", algo="vic", overlap=True, utd=1.125, option_length=10,
                          interleave=inter))
        assert tr.interleave_env == inter
        out.append(jax.device_get(tr.chunk(tr.init())[0]))
    for a, b in zip(jax.tree.leaves(out[0]), jax.tree.leaves(out[1])):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_auto_interleave_is_on_only_where_it_can_run_on_one_gpu(monkeypatch):
    """interleave=None (the `fast` preset): the trainer interleaves where `interleave_ok`, on a
    GPU with one device, and quietly steps the env first elsewhere (no error, unlike --interleave)."""
    from jaxskills.train.config import make_config

    assert make_config("fast", "halfcheetah").interleave is None and make_config("paper").interleave is False
    auto = lambda **kw: Trainer(dataclasses.replace(tiny(overlap=True, **kw), interleave=None)).interleave_env
    assert not auto(env="test_substep_point", utd=1.125)  # the CPU: off
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert auto(env="test_substep_point", utd=1.125)  # a GPU, an env with substeps, 9 updates
    assert not auto(env="test_point_goal")  # no physics substeps: off, no error
    assert not auto(env="test_substep_point", utd=0.25)  # 2 updates for 4 substeps: off
    assert auto(env="test_substep_point", utd=1.125, devices=0)  # all local devices = this one: on
    import jaxskills.train.trainer as trainer_mod  # two devices (a mesh): off, as SPMD is untested interleaved
    monkeypatch.setattr(jax, "local_device_count", lambda: 2)
    monkeypatch.setattr(trainer_mod, "data_mesh", lambda d: "a mesh of 2")
    assert not auto(env="test_substep_point", utd=1.125, devices=2)


def _sac_pair(knob, one_pass=False):
    """Two small SACs, the second with `knob(sac)` applied, a perturbed state, a batch, keys."""
    B, obs, act = 16, 5, 2
    cfg = SACConfig(hidden=(16, 16), auto_alpha=True, tau=0.1)
    sac, alt = SAC(cfg, obs, act, one_pass=one_pass), SAC(cfg, obs, act, one_pass=one_pass)
    knob(alt)
    st = sac.init(jax.random.PRNGKey(0))
    st = st.replace(q=jax.tree.map(lambda x: x + 0.05, st.q), policy=jax.tree.map(lambda x: x + 0.05, st.policy))
    k = jax.random.split(jax.random.PRNGKey(1), 4)
    b = Batch(jax.random.normal(k[0], (B, obs)), jnp.tanh(jax.random.normal(k[1], (B, act))),
              jax.random.normal(k[2], (B,)), jnp.ones(B), jax.random.normal(k[3], (B, obs)))
    return sac, alt, st, b, k


def _same_init(alt, ts):
    """alt's initial state is ts, tree and values: the same parameters, initialised alike."""
    got = alt.init()
    assert jax.tree.structure(got) == jax.tree.structure(ts)
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(ts)):
        np.testing.assert_array_equal(x, y)


def _same_update(sac, alt, st, b, key):
    """The two SACs' updates give the same state and metrics to float rounding, and they step."""
    (want, m), (got, m_alt) = jax.jit(sac.update)(st, b, key), jax.jit(alt.update)(st, b, key)
    for x, y in zip(jax.tree.leaves((want, m)), jax.tree.leaves((got, m_alt))):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
    assert not np.allclose(jax.tree.leaves(want.q)[0], jax.tree.leaves(st.q)[0])


def test_ensemble_mlp_is_each_member_as_a_relu_mlp_and_its_split_input_the_concatenation():
    """EnsembleMLP (the twin critic's and the one pass's batched members): member m's output is
    the plain ReLU MLP of its own layers (no ReLU after the last), and apply_split on parts equals
    apply on their concatenation, each also with bias_in_dot; a one-layer net (apply_split alone)."""
    from jaxskills.rl.networks import EnsembleMLP

    def plain(layers, x):
        for i, l in enumerate(layers):
            x = (np.maximum(x, 0) if i else x) @ np.asarray(l["w"]) + np.asarray(l["b"])
        return x

    s, a = jax.random.normal(jax.random.PRNGKey(1), (6, 5)), jax.random.normal(jax.random.PRNGKey(2), (6, 2))
    x = jnp.concatenate([s, a], -1)
    for hidden in ((8, 4), ()):
        net = EnsembleMLP(hidden, 3, 2)
        params = jax.tree.map(lambda v: v + 0.1, net.init(jax.random.PRNGKey(0), 7))  # nonzero biases
        for bias_in_dot in (False, True):
            net.bias_in_dot = bias_in_dot
            out = net.apply(params, jnp.broadcast_to(x, (2,) + x.shape))
            for m in range(2):
                np.testing.assert_allclose(out[m], plain([{k: v[m] for k, v in l.items()} for l in params], x),
                                           rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(net.apply_split(params, [s, a]), out, rtol=1e-5, atol=1e-5)


def test_split_matmuls_drop_the_concatenations_and_keep_the_numbers(monkeypatch):
    """Trainer.set_split_matmuls: the twin critic's first layer as s W_s + a W_a + b in the
    trainer's chunk (SAC's losses one by one) and the policy's output layer as two matmuls (mean,
    log-std): SAC's update traces three fewer [s, a] concatenations (one per critic call site),
    keeps its parameter trees and gives the same numbers to float rounding."""
    from jaxskills.rl.networks import EnsembleMLP

    ref, alt = Trainer(tiny(sac_pass="separate")), Trainer(tiny(sac_pass="separate"))
    alt.set_split_matmuls(True)
    ts = ref.init()
    _same_init(alt, ts)
    calls, real = [], EnsembleMLP.apply_split
    monkeypatch.setattr(EnsembleMLP, "apply_split", lambda self, p, parts: calls.append(len(parts)) or real(self, p, parts))
    jax.eval_shape(ref.chunk, ts)
    assert not calls
    jax.eval_shape(alt.chunk, ts)
    assert calls and set(calls) == {2}  # [obs, act]: the critic loss (s, a), its target (s', a'), the actor (s, π(s))

    sac, sac_s, st, b, k = _sac_pair(lambda s: s.set_split_matmuls(True))
    n_cat = lambda s: str(jax.make_jaxpr(s.update)(st, b, k[0])).count("concatenate")
    assert n_cat(sac_s) <= n_cat(sac) - 3  # the three [s, a] call sites
    n_dot = lambda s: str(jax.make_jaxpr(s.policy_net.apply)(st.policy, b.obs)).count("dot_general")
    assert (n_dot(sac), n_dot(sac_s)) == (3, 4)  # the output layer as two matmuls
    for x, y in zip(sac.policy_net.apply(st.policy, b.obs), sac_s.policy_net.apply(st.policy, b.obs)):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-6)
    _same_update(sac, sac_s, st, b, k[0])


@pytest.mark.parametrize("sac_pass", ["separate", "one"])
def test_bias_in_dot_keeps_the_parameters_and_the_numbers(monkeypatch, sac_pass):
    """Trainer.set_bias_in_dot: every layer of the policy, the twin critic and DIAYN's discriminator
    computes x W + b as [1, x] [b; W] in the trainer's chunk (traced; the one pass joins the
    discriminator to the critic ensemble); same parameter trees, and SAC's update and the
    discriminator's loss give the same numbers to float rounding."""
    import jaxskills.rl.networks as nets

    calls = []
    real = nets.dot_with_bias
    monkeypatch.setattr(nets, "dot_with_bias", lambda x, w, b: calls.append(w.shape) or real(x, w, b))
    ref, alt = Trainer(tiny(sac_pass=sac_pass, num_skills=5)), Trainer(tiny(sac_pass=sac_pass, num_skills=5))
    alt.set_bias_in_dot(True)
    ts = ref.init()
    jax.eval_shape(ref.chunk, ts)
    assert not calls
    _same_init(alt, ts)
    calls.clear()  # (alt's init ran its layers too)
    jax.eval_shape(alt.chunk, ts)
    h, K = tiny().hidden[0], 5
    assert (h, 2 * alt.act_size) in calls  # the policy's output layer
    assert any(len(s) == 3 for s in calls), sorted(set(calls))  # the twin critic (or the one pass ensemble), batched
    assert (h, K) in calls or any(len(s) == 3 and s[-1] == K for s in calls)  # the discriminator (own or joined)

    sac, sac_b, st, b, k = _sac_pair(lambda s: s.set_bias_in_dot(True), one_pass=sac_pass == "one")
    _same_update(sac, sac_b, st, b, k[0])
    B = b.obs.shape[0]
    d, d_b = ref.objective.disc, alt.objective.disc
    p = jax.tree.map(lambda x: x + 0.05, d.init(jax.random.PRNGKey(2)).params)
    x, z = jax.random.normal(k[1], (B,) + d.in_shape), jnp.arange(B) % K
    np.testing.assert_allclose(d_b.loss(p, x, z)[0], d.loss(p, x, z)[0], rtol=1e-5)


def test_brax_env_in_substeps_equals_its_step():
    """The brax adapter's step in parts (step_begin, n_frames substeps, step_end) is its step;
    an env that changes the action before its physics (inverted_pendulum scales it) has none."""
    assert make_env("inverted_pendulum", "spring", 5, 2).n_substeps == 0
    venv = make_env("hopper", "spring", 5, 2)  # (compiles in 2/3 of halfcheetah's time)
    vs = venv.reset(jax.random.PRNGKey(0))
    a = jax.random.uniform(jax.random.PRNGKey(1), (2, venv.action_size), minval=-1, maxval=1)

    def parts(vs, a, k):
        c = venv.step_begin(vs, a)
        c = jax.lax.fori_loop(0, venv.n_substeps, lambda i, c: venv.substep(c, a), c)
        return venv.step_end(vs, a, c, k)

    assert venv.n_substeps > 1
    ref, got = jax.jit(venv.step)(vs, a, jax.random.PRNGKey(2)), jax.jit(parts)(vs, a, jax.random.PRNGKey(2))
    for x, y in zip(jax.tree.leaves(ref), jax.tree.leaves(got)):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5)
