"""Core trainer: formulas, buffer, episode boundaries, learning, determinism, validation."""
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
from jaxskills.objectives.options import OptionObjective, OptionSpec
from jaxskills.rl import replay
from jaxskills.rl.networks import tanh_gaussian
from jaxskills.rl.sac import SAC, Batch, SACConfig
from jaxskills.train.config import validate
from jaxskills.train import step as train_step
from jaxskills.train.loop import CheckpointPolicy, train
from jaxskills.train.trainer import Trainer, Tuning
from tests.conftest import tiny


# --- formulas -----------------------------------------------------------------------------
def test_diayn_reward_is_log_q_minus_log_p():
    K, obs = 5, 3
    d = OptionObjective(OptionSpec(num_options=K, hidden=(8,)), obs)  # DIAYN: the spec's defaults
    st = d.init(jax.random.PRNGKey(0))
    x = jax.random.normal(jax.random.PRNGKey(1), (6, obs))
    z = jnp.array([0, 1, 2, 3, 4, 0])
    # by hand: relu MLP then log-softmax, in numpy float64
    p = jax.tree.map(np.asarray, st.disc.params)["params"]
    h = np.maximum(np.asarray(x, np.float64) @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"], 0)
    logits = h @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"]
    logq = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    want = logq[np.arange(6), np.asarray(z)] + np.log(K)

    class B:  # only the fields the reward reads
        next_obs, obs = x, x * 0 + 100.0  # the reward must use s_{t+1}, not s_t

    B.z = z
    np.testing.assert_allclose(d.reward(st, B), want, rtol=1e-5, atol=1e-5)
    d2 = OptionObjective(OptionSpec(num_options=K, hidden=(8,), add_log_p=False), obs)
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


def test_sac_update_equals_an_adam_step_on_each_loss():
    """`update` = an Adam step on each of critic_loss, actor_loss and alpha_loss at the pre-step
    parameters, then Polyak."""
    B, obs, act = 16, 5, 2
    sac = SAC(SACConfig(hidden=(16, 16), auto_alpha=True, tau=0.1), obs, act)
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


def test_trainer_transitions_resample_z_at_every_reset_and_mask_bootstrap():
    cfg = tiny(env="test_counter", num_envs=256, num_skills=50, episode_length=6)  # term at t=4
    tr = Trainer(cfg)
    ts = tr.init()
    step = jax.jit(lambda ts, k: train_step.transition(tr.spec, ts, k))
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
    """--schedule interleave where the env has no physics substeps: one ConfigError (the CLI's one-line
    exit 2), raised before the run dir is made."""
    from jaxskills.train.errors import ConfigError

    with pytest.raises(ConfigError, match="--schedule interleave can.t run here: test_point_goal"):
        train(tiny(env="test_point_goal", schedule="interleave"), str(tmp_path / "r"), quiet=True)
    assert not (tmp_path / "r").exists()


def test_updates_presample_in_blocks_where_all_would_not_fit():
    """Past `Tuning.presample_floats`, an iteration's U = 4 updates draw their batches in blocks
    (the largest divisor of U that fits: 2 here; 1 where not even two fit), in a loop over
    blocks; the run trains."""
    cfg = tiny(env="test_point_goal", utd=0.5)  # U = 4 updates per iteration
    buf = Trainer(cfg).init().buffer
    per_update = train_step.floats_per_update(Trainer(cfg).spec, buf)
    tr = Trainer(cfg, Tuning(presample_floats=3 * per_update))
    assert tr.updates_per_iter == 4 and train_step.update_block(tr.spec, buf) == 2
    B, W = tr.cfg.batch_size, buf.data.shape[-1]  # a presampled block: [updates, B, row width]
    jaxpr = str(jax.make_jaxpr(partial(train_step.chunk, tr.spec))(tr.init())).replace(" ", "")
    assert f"[2,{B},{W}]" in jaxpr and f"[4,{B},{W}]" not in jaxpr
    ts, m = tr.chunk(tr.fill(tr.init())[0])
    assert bool(m["finite"]) and float(m["updates"]) > 0 and np.isfinite(float(m["q_loss"]))
    one = Trainer(cfg, Tuning(presample_floats=per_update - 1))
    assert train_step.update_block(one.spec, buf) == 1
    ts, m = one.chunk(one.fill(one.init())[0])
    assert bool(m["finite"]) and np.isfinite(float(m["q_loss"]))


def test_unrolled_update_loop_matches():
    """`Tuning.update_unroll` (updates per trip of the update scan) changes the compiled loop,
    not the numbers."""
    out = []
    for unroll in (1, 2):
        tr = Trainer(tiny(env="test_point_goal", utd=0.625), Tuning(update_unroll=unroll))  # 5 updates: 4 scanned
        assert ("unroll=2" in str(jax.make_jaxpr(partial(train_step.chunk, tr.spec))(tr.init()))) == (unroll == 2)  # the knob acts
        ts, _ = tr.chunk(tr.fill(tr.init())[0])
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
    assert tr.update_unroll == 2 and tr.sac.flat


def test_flat_parameters_train_like_the_per_leaf_layout():
    """--flat-params stores the policy, the twin critic (and its target) and the discriminator
    as one vector each: the state holds vectors, and a chunk (2 vmapped seeds) ends with the
    same networks as the per-leaf layout, unravelled."""
    cfg = tiny(env="test_point_goal", num_seeds=2)
    out = {}
    for flat in (True, False):
        tr = Trainer(dataclasses.replace(cfg, flat_params=flat))
        ts = tr.init_state()
        assert (ts.sac.policy.__class__.__name__ != "dict") == flat
        ts, _ = tr.train_fill(ts)
        ts, m = tr.train_chunk(ts)
        assert bool(jnp.all(m["finite"])) and float(m["updates"][0]) > 0
        if flat:
            assert ts.sac.q.ndim == ts.obj.disc.params.ndim == 2  # [seeds, size]
        d = tr.objective.disc
        out[flat] = (jax.vmap(tr.sac.pi)(ts.sac.policy), jax.vmap(tr.sac.qp)(ts.sac.q),
                     jax.vmap(tr.sac.qp)(ts.sac.q_target), jax.vmap(d.tree)(ts.obj.disc.params))
    assert jax.tree.structure(out[True]) == jax.tree.structure(out[False])
    for a, c in zip(jax.tree.leaves(out[True]), jax.tree.leaves(out[False])):
        np.testing.assert_allclose(a, c, rtol=1e-3, atol=1e-4)


def test_flat_params_default_follows_the_backend_and_is_recorded(tmp_path):
    """--flat-params defaults to the backend (off on this CPU) and config.json records the
    concrete value; a config.json from before the field reads back as per-leaf; a SAC state in
    one layout converts to the other (a skill run reused with another --flat-params)."""
    import json

    from jaxskills.train.config import resolve_auto
    from jaxskills.train.rundir import load_config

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
    flat = Trainer(dataclasses.replace(cfg, flat_params=True))
    st = tree.sac.init(jax.random.PRNGKey(0))
    st_flat = flat.sac.in_layout(st)
    assert st_flat.policy.ndim == 1 and st_flat.q_target.ndim == 1
    back = tree.sac.in_layout(st_flat)
    for a, c in zip(jax.tree.leaves((back.policy, back.q)), jax.tree.leaves((st.policy, st.q))):
        np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize("algo", ["vic", "valor"])
def test_flat_parameters_with_the_gpu_path_for_every_objective(tmp_path, algo):
    """Flat parameters (the GPU's layout) for the end-paid objectives: a run trains finite,
    checkpoints and reads back (report's loader) in its flat layout on this CPU."""
    from jaxskills.analysis.report import load_run

    kw = {} if algo == "valor" else dict(option_length=10)
    cfg = tiny(algo=algo, env="test_point_goal", flat_params=True, total_steps=400, **kw)
    tr = Trainer(cfg)
    _, ts, rows, _ = train(cfg, run_dir=str(tmp_path / "r"), quiet=True, evaluate=False, trainer=tr)
    assert rows[-1]["finite"] and ts.sac.policy.ndim == 1 and ts.obj.disc.params.ndim == 1
    _, tr2, step, ts2, _ = load_run(str(tmp_path / "r"), log=lambda m: None)
    np.testing.assert_array_equal(ts2.sac.policy, ts.sac.policy)


def test_the_buffer_fills_in_its_own_program_and_training_has_no_readiness_cond():
    """`fill` runs the iterations before min_replay (env steps alone) as one scan; the training
    chunk then has no readiness cond (its only cond is the env's reset, as in `fill`; with fewer
    than one update per iteration, also the one that picks the iterations that update), and
    the loop logs the intervals after the fill: the first updates at min_replay rows, as before."""
    cfg = tiny(env="test_point_goal", utd=0.625)  # 5 updates per iteration; min_replay 64 = 8 iterations
    tr = Trainer(cfg)
    assert tr.fill_iters == 7 and tr.num_chunks == 2  # iteration 8 inserts the 64th row, then updates
    ts, finite = tr.fill(tr.init())
    assert bool(finite) and int(ts.iteration) == 7 and int(ts.buffer.size) == 56
    conds = lambda f: str(jax.make_jaxpr(f)(ts)).count("cond[")
    assert conds(partial(train_step.chunk, tr.spec)) == conds(partial(train_step.fill, tr.spec)) == 1
    sparse = Trainer(tiny(env="test_point_goal", utd=0.0625))  # an update every 2nd iteration
    assert conds(partial(train_step.chunk, sparse.spec)) == conds(partial(train_step.fill, sparse.spec)) + 1
    _, ts, rows, _ = train(cfg, quiet=True, trainer=tr, evaluate=False)
    assert [r["env_steps"] for r in rows] == [456, 856] and [r["updates"] for r in rows] == [250, 250]
    assert int(ts.iteration) == 107
    assert Trainer(tiny(env="test_point_goal", schedule="overlap")).fill_iters == 8  # the buffer before the insert
    assert Trainer(tiny(env="test_point_goal", min_replay=65)).fill_iters == 8


def test_resume_without_the_buffer_refills_min_replay_before_updating(tmp_path):
    """--no-checkpoint-buffer: the resumed run's buffer is empty, so it fills min_replay new rows
    again (not iteration·num_envs rows, which it no longer has) before its next update."""
    cfg = tiny(env="test_point_goal", total_steps=512, log_every=64, min_replay=96)  # 8 iterations an interval
    tr = Trainer(cfg)
    assert tr.fill_iters == 11 and tr.num_chunks == 7
    d = str(tmp_path / "r")
    run = lambda **kw: train(cfg, run_dir=d, quiet=True, evaluate=False, trainer=tr,
                              checkpoints=CheckpointPolicy(buffer=False), **kw)
    first = run(stop_after_chunks=3)[2]
    assert [r["env_steps"] for r in first] == [152, 216, 280] and [r["updates"] for r in first] == [16] * 3
    _, ts, rows, _ = run(resume=True)
    # 35 iterations, 11 to refill, then intervals to 512 env steps (64 iterations): 46 + 3 x 8
    assert [r["env_steps"] for r in rows] == [432, 496, 560] and [r["updates"] for r in rows] == [16] * 3
    assert int(ts.buffer.size) == 8 * 35


def test_a_non_finite_observation_makes_the_interval_non_finite():
    """A NaN in the env's state reaches the stored rows: the fill-up and the interval report it
    (so the loop stops before logging or checkpointing it) even when no update has sampled it."""
    tr = Trainer(tiny(env="test_point_goal", min_replay=1000, total_steps=1200))  # 124 iterations of fill
    ts, finite = tr.fill(tr.init())
    assert bool(finite)
    inner = ts.env.env
    bad = ts.replace(env=ts.env.replace(env=inner.replace(obs=inner.obs.at[0, 0].set(jnp.nan))))
    _, finite = tr.fill(jax.tree.map(jnp.copy, bad))
    assert not bool(finite)
    _, m = tr.chunk(bad)
    assert not bool(m["finite"])


def test_updates_start_when_a_rounded_down_buffer_is_full():
    """The buffer holds buffer_size rounded down to a multiple of num_envs (100 of 102 rows at 4
    envs): with --min-replay 102 the updates start once it is full, not never."""
    tr = Trainer(tiny(env="test_point_goal", num_envs=4, buffer_size=102, min_replay=102, log_every=100, total_steps=200))
    assert tr.buffer_capacity == 100 and tr.min_rows == 100
    assert tr.fill_iters == 24  # iteration 25 inserts the 100th row, then updates
    ts, _ = tr.fill(tr.init())
    assert int(ts.buffer.size) == 96


@pytest.mark.parametrize("algo", ["diayn", "vic"])
def test_overlap_updates_see_the_buffer_before_this_steps_rows(algo):
    """--schedule overlap: an iteration's updates sample the buffer (and VIC's option-end rows)
    as they were before its env step, so they do not depend on it (perturbing the env's
    observation changes the new rows but not the updates); serial samples the new rows at once.
    The rows join one iteration later, so the fill-up is one iteration longer."""
    out = {}
    for overlap in (False, True):
        tr = Trainer(tiny(env="test_point_goal", algo=algo, schedule="overlap" if overlap else "serial", utd=0.5,
                           option_length=10))
        assert tr.schedule == ("overlap" if overlap else "serial")
        it = jax.jit(partial(train_step.iteration, tr.spec))
        ts, _ = tr.fill(tr.init())
        for _ in range(9 - tr.fill_iters):  # 9 iterations: past min_replay 64 either way; options end next (t = 10)
            ts, _ = it(ts)
        far = ts.replace(env=ts.env.replace(env=ts.env.env.replace(obs=ts.env.env.obs + 50.0)))
        (a, _), (b, _) = it(ts), it(far)
        # what the updates change: SAC and the objective's networks (not the rows it keeps, e.g. VIC's ends)
        nets = lambda t: jax.tree.leaves((t.sac, jax.tree.map(lambda x: None if isinstance(x, replay.ReplayState) else x, t.obj,
                                                               is_leaf=lambda x: isinstance(x, replay.ReplayState))))
        same = [np.allclose(x, y) for x, y in zip(nets(a), nets(b))]
        assert all(same) == overlap, (overlap, same)
        assert not np.allclose(a.buffer.data, b.buffer.data)  # the new rows are inserted either way
        out[overlap] = tr.fill_iters + 1  # the first iteration that updates
    assert out == {False: 8, True: 9}
    from jaxskills.train.config import make_config

    assert make_config("fast", "halfcheetah").schedule == "auto"  # the accelerator preset
    assert make_config("paper", "halfcheetah").schedule == make_config("demo", "halfcheetah").schedule == "serial"


def test_interleaved_env_substeps_train_like_stepping_the_env_first():
    """--schedule interleave runs the env's physics substeps inside the update loop, one beside
    every min((U − 1) // n_substeps, interleave_max) updates: the same training as overlap's
    env step first, also with fewer updates per substep (the rest after, in the usual loop). To
    float rounding, which training amplifies (a 1e-7 change of the env state grows to 7e-4 in the
    parameters over the next interval), so each check is short."""
    cfg = tiny(env="test_substep_point", schedule="overlap", utd=1.125)  # U = 9 updates, 4 substeps: 2 per substep
    trs, out, loops = [], [], []
    for schedule in ("overlap", "interleave"):
        tr = Trainer(dataclasses.replace(cfg, schedule=schedule))
        assert not tr.interleave_problems() and tr.schedule == schedule
        ts, _ = tr.fill(tr.init())
        for _ in range(5):
            ts, _ = jax.jit(partial(train_step.iteration, tr.spec))(ts)
        trs.append(tr)
        out.append(jax.device_get(ts))
        loops.append(str(jax.make_jaxpr(partial(train_step.chunk, tr.spec))(ts)))
    close = lambda x, y: [np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
                          for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(y))]
    close(out[0], out[1])
    # the U − 1 = 8 updates after the first: one loop of 8, or 4 trips of 2 updates and a substep
    assert "length=8" in loops[0] and "length=8" not in loops[1] and "length=4" in loops[1]
    capped = Trainer(dataclasses.replace(cfg, schedule="interleave"), Tuning(interleave_max=1))
    assert train_step.interleave_per_substep(capped.spec) == 1 and train_step.interleave_per_substep(trs[1].spec) == 2
    ts, _ = capped.fill(capped.init())  # 4 trips of 1 update and a substep, then the other 4 updates
    for _ in range(5):
        ts, _ = jax.jit(partial(train_step.iteration, capped.spec))(ts)
    close(out[0], ts)
    assert str(jax.make_jaxpr(partial(train_step.chunk, capped.spec))(ts)).count("length=4") >= 2
    with pytest.raises(ValueError, match="--schedule interleave can't run here: test_point_goal .* has 0 physics substeps"):
        Trainer(tiny(env="test_point_goal", schedule="interleave"))
    with pytest.raises(ValueError, match=r"4 physics substeps need >= 5 updates per iteration .*, here 2 \(num_envs x utd = 8 x 0.25\)$"):
        Trainer(tiny(env="test_substep_point", utd=0.25, schedule="interleave"))
    assert Trainer(tiny(env="test_substep_point", schedule="overlap", utd=0.25)).interleave_problems()  # 2 updates, 4 substeps
    t = Trainer(tiny(env="test_substep_point", utd=1.125))  # 9 updates, 4 substeps
    assert t.interleave_problems() == []
    t = Trainer(tiny(env="test_substep_point", utd=1.125), Tuning(presample_floats=1))  # batches one by one
    assert [w.split(",")[0] for w in t.interleave_problems()] == ["the iteration's 9 batches must be drawn at once"]


def test_interleave_trains_vic_like_the_env_step_first():
    """The `fast` preset interleaves on a GPU for every algorithm: VIC's options, which end and
    chain (s0 <- s_f), see the same env steps with the physics inside the update loop. (VALOR
    too, checked by hand: 2e-6 apart after one interval; its decoder's compile is 65 s of CI.)"""
    out = []
    for inter in (False, True):
        tr = Trainer(tiny(env="test_substep_point", algo="vic", utd=1.125, option_length=10,
                          schedule="interleave" if inter else "overlap"))
        assert tr.schedule == ("interleave" if inter else "overlap")
        out.append(jax.device_get(tr.chunk(tr.fill(tr.init())[0])[0]))
    for a, b in zip(jax.tree.leaves(out[0]), jax.tree.leaves(out[1])):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_auto_schedule_interleaves_only_where_it_can_run_on_one_gpu(monkeypatch):
    """--schedule auto (the `fast` preset): the trainer interleaves where it can run, on a GPU
    with one device, and quietly overlaps elsewhere (no error, unlike --schedule interleave)."""
    auto = lambda **kw: Trainer(tiny(schedule="auto", **kw)).schedule
    assert auto(env="test_substep_point", utd=1.125) == "overlap"  # the CPU
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert auto(env="test_substep_point", utd=1.125) == "interleave"  # a GPU, an env with substeps, 9 updates
    assert auto(env="test_point_goal") == "overlap"  # no physics substeps: no error
    assert auto(env="test_substep_point", utd=0.25) == "overlap"  # 2 updates for 4 substeps
    assert auto(env="test_substep_point", utd=1.125, devices=0) == "interleave"  # all local devices = this one
    import jaxskills.train.layout as layout_mod  # two devices (a mesh): off, as SPMD is untested interleaved
    monkeypatch.setattr(jax, "local_device_count", lambda: 2)
    monkeypatch.setattr(layout_mod, "data_mesh", lambda d: "a mesh of 2")
    assert auto(env="test_substep_point", utd=1.125, devices=2) == "overlap"


def test_schedule_flag_and_old_configs_map_to_one_schedule():
    """--schedule picks the order under every preset; a saved config's retired overlap /
    interleave fields map to the schedule they meant; make_config refuses them as unknown fields."""
    from experiments.common import build_parser
    from jaxskills.train.config import make_config
    from jaxskills.train.migrate import migrate_config

    for preset, argv, want in (("demo", [], "serial"), ("fast", [], "auto"),
                               ("fast", ["--schedule", "overlap"], "overlap"),
                               ("demo", ["--schedule", "interleave"], "interleave")):
        assert build_parser(make_config(preset), "").parse_args(argv).schedule == want, (preset, argv)
    with pytest.raises(ValueError, match="unknown config field.*overlap"):
        make_config(overlap=True)
    for old, want in (({"overlap": False, "interleave": False}, "serial"), ({"overlap": True, "interleave": False}, "overlap"),
                      ({"overlap": True, "interleave": None}, "auto"), ({"overlap": True, "interleave": True}, "interleave"),
                      ({"overlap": True}, "overlap")):
        new, notes = migrate_config({**old, "lr": 1.0})
        assert new == {"schedule": want, "lr": 1.0} and len(notes) == 1, (old, new)
    assert migrate_config({"schedule": "serial", "lr": 1.0}) == ({"schedule": "serial", "lr": 1.0}, [])


def test_a_retired_flag_is_refused_in_one_line_naming_the_new_one(capsys):
    from experiments.common import build_parser
    from jaxskills.train.config import make_config

    for argv, want in ((["--overlap"], "--overlap is retired: use --schedule overlap"),
                       (["--num-envs", "4", "--interleave"], "--interleave is retired: use --schedule interleave"),
                       (["--no-overlap=1"], "--no-overlap is retired: use --schedule serial")):
        with pytest.raises(SystemExit) as e:
            build_parser(make_config("demo"), "").parse_args(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and err == [f"error: {want} (see --help)"], err


def test_ensemble_mlp_is_each_member_as_a_relu_mlp():
    """EnsembleMLP (the twin critic's batched members, and benchmarks/sac_one_pass.py's): member m's output is
    the plain ReLU MLP of its own layers (no ReLU after the last); also a one-layer net."""
    from jaxskills.rl.networks import EnsembleMLP

    def plain(layers, x):
        for i, l in enumerate(layers):
            x = (np.maximum(x, 0) if i else x) @ np.asarray(l["w"]) + np.asarray(l["b"])
        return x

    x = jax.random.normal(jax.random.PRNGKey(1), (6, 7))
    for hidden in ((8, 4), ()):
        net = EnsembleMLP(hidden, 3, 2)
        params = jax.tree.map(lambda v: v + 0.1, net.init(jax.random.PRNGKey(0), 7))  # nonzero biases
        out = net.apply(params, jnp.broadcast_to(x, (2,) + x.shape))
        for m in range(2):
            np.testing.assert_allclose(out[m], plain([{k: v[m] for k, v in l.items()} for l in params], x),
                                       rtol=1e-5, atol=1e-5)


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
