"""VIC, VALOR, the proposal and the design-axis switches. CPU, small."""
import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskills.objectives.options import OptionObjective, OptionSpec
from jaxskills.objectives.valor import TrajectoryDecoder, next_k
from jaxskills.objectives.vic import LearnedPrior
from jaxskills.rl import replay
from jaxskills.train.config import validate
from jaxskills.train import step as train_step
from jaxskills.train.trainer import Trainer
from tests.conftest import tiny


# --- VIC ------------------------------------------------------------------------------------
def test_prior_reinforce_raises_probability_of_higher_reward_options():
    K = 4
    prior = LearnedPrior(3, K, (8,), lr=0.05)
    st = prior.init(jax.random.PRNGKey(0))
    s0 = jnp.tile(jnp.array([[0.3, -0.2, 1.0]]), (4 * 50, 1))
    z = jnp.tile(jnp.arange(K), 50)
    ret = jnp.array([0.0, 2.0, 1.0, 3.0])[z]  # r_I of each option, hand-built
    p0 = jnp.exp(prior.log_probs(st.params, s0[:1]))[0]
    st2, _ = prior.reinforce_step(st, s0, z, ret, jnp.ones(z.shape))
    dp = np.asarray(jnp.exp(prior.log_probs(st2.params, s0[:1]))[0] - p0)
    assert list(np.argsort(dp)) == [0, 2, 1, 3], dp  # ordered as the rewards
    assert dp[3] > 0 > dp[0]


@pytest.fixture(scope="module")
def vic_rollout():
    """10 steps of VIC through the step's `transition`: T = 7, options of k = 3 steps."""
    cfg = tiny(algo="vic", env="maze_open", num_envs=4, episode_length=7, option_length=3)
    tr = Trainer(cfg)
    ts = tr.init()
    step = jax.jit(lambda ts, k: train_step.transition(tr.spec, ts, k))
    trs, opts = [], [ts.opt]
    for i in range(10):
        env, opt, t, _ = step(ts, jax.random.PRNGKey(i))
        ts = ts.replace(env=env, opt=opt)
        trs.append(t)
        opts.append(opt)
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *trs)
    return tr, ts, trs, opts, stacked


def test_vic_options_end_every_k_and_chain_s0_from_s_f(vic_rollout):
    tr, ts, trs, opts, _ = vic_rollout
    ends = [bool(t.option_end.all()) for t in trs]
    # steps 1..10: own ends at 3, 6, (7 truncates mid-option), 10 = 3 steps into episode 2
    assert ends == [False, False, True, False, False, True, False, False, False, True], ends
    assert bool(trs[6].truncated.all()) and not bool(trs[6].option_end.any())
    for i in (2, 5):  # the option after an own end starts at its s_f, t = 0, no reset
        np.testing.assert_array_equal(opts[i + 1].s0, trs[i].next_obs)
        np.testing.assert_array_equal(opts[i + 1].t, 0)
        np.testing.assert_array_equal(trs[i + 1].s0, trs[i].next_obs)
    start = np.asarray(opts[0].s0)  # after the truncation: the reset obs (maze start)
    np.testing.assert_allclose(opts[7].s0, start)
    assert not np.allclose(trs[2].next_obs, start)  # (the chained s0 really differs from it)


def test_vic_reward_only_at_option_end_and_mask(vic_rollout):
    tr, ts, trs, opts, b = vic_rollout
    o = tr.objective
    r = np.asarray(o.reward(ts.obj, b))  # [10, n]
    end = np.asarray(b.option_end | b.terminated)
    assert np.all(r[~end] == 0.0) and np.all(r[end] != 0.0)
    mask = np.asarray(o.bootstrap_mask(b))
    np.testing.assert_array_equal(mask, 1.0 - end)  # option end: no bootstrap
    assert mask[6].min() == 1.0  # mid-option truncation: bootstrap (the option would go on)
    left = np.asarray(o.policy_input(b.obs, b.z, b.t - 1))[..., -1]  # time left in the option
    np.testing.assert_allclose(left[:3, 0], [1.0, 2 / 3, 1 / 3], rtol=1e-6)


def test_learned_termination_is_a_stop_action_capped_at_max_length():
    o = OptionObjective(OptionSpec(4, prior="learned", duration="learned", disc_input="s0_sf",
                                   max_option_length=5, hidden=(8,)), 2)
    assert o.extra_action_size == 1

    class Opt:
        t = jnp.array([1, 2, 5, 5])

    a = jnp.array([[0.0, 0.5], [0.0, -0.5], [0.0, -0.9], [0.0, 0.1]])  # last dim: stop
    np.testing.assert_array_equal(o.option_ends(None, Opt, None, a), [True, False, True, True])


# --- VALOR ----------------------------------------------------------------------------------
def test_valor_memory_keeps_n_equally_spaced_points():
    d = TrajectoryDecoder(2, 4, episode_length=8, num_points=4, hidden=8, lr=1e-3)  # k = 2
    m = d.init_memory(jnp.zeros(2))
    for t in range(1, 9):
        m = d.update_memory(m, jnp.array([float(t), 0.0]), jnp.asarray(t))
        if t == 5:
            early = m  # an episode terminated at t = 5: later points stay at s_5
    np.testing.assert_array_equal(m[:, 0], [0, 2, 4, 6, 8])
    np.testing.assert_array_equal(early[:, 0], [0, 2, 4, 5, 5])
    np.testing.assert_array_equal(d.features(None, None, m)[:, 0], [2, 2, 2, 2])


def test_valor_decoder_learns_separable_trajectories():
    K, N = 4, 5
    d = TrajectoryDecoder(2, K, episode_length=50, num_points=N, hidden=16, lr=1e-2)
    st = d.init(jax.random.PRNGKey(0))

    def batch(key, n=128):  # context c walks in direction 2πc/K, plus noise
        k1, k2 = jax.random.split(key)
        c = jax.random.randint(k1, (n,), 0, K)
        ang = 2 * jnp.pi * c / K
        step = 0.5 * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)
        pts = jnp.arange(N + 1)[None, :, None] * step[:, None] + 0.2 * jax.random.normal(k2, (n, N + 1, 2))
        return d.features(None, None, pts), c

    @jax.jit
    def train(st, key):
        return d.step(st, *batch(key))

    for i in range(100):
        st, m = train(st, jax.random.PRNGKey(i))
    x, c = batch(jax.random.PRNGKey(999), 512)
    acc = float(jnp.mean(jnp.argmax(d.log_probs(st.params, x), -1) == c))
    assert acc > 0.9, acc  # chance 0.25


def test_valor_default_reward_is_log_p_d_alone():
    """VALOR pays log P_D(c|τ) (Achiam et al.); --add-log-p adds log K; the other presets pay the
    MI form by default; a flag given wins."""
    from jaxskills.objectives.base import Transition
    from jaxskills.objectives.options import from_config
    from jaxskills.train.config import make_config

    assert make_config("demo", "hopper", algo="valor").add_log_p is False
    assert make_config("paper", "hopper", algo="valor", add_log_p=True).add_log_p is True
    assert make_config("demo", "hopper", algo="vic").add_log_p and make_config("demo", "hopper").add_log_p
    n, d = 6, 2
    rs = []
    for add in (None, True):
        o = from_config(tiny(algo="valor", env="maze_open", episode_length=20, traj_points=4,
                             lstm_hidden=4, add_log_p=add), d)
        st = o.init(jax.random.PRNGKey(0))
        obs = jax.random.normal(jax.random.PRNGKey(1), (n, d))
        mem = jax.vmap(o.init_memory)(obs)
        end = jnp.arange(n) % 2 == 0
        b = Transition(obs, jnp.zeros((n, 2)), obs, jnp.arange(n) % 2, obs, jnp.full(n, 20), jnp.zeros(n),
                       jnp.zeros(n, bool), end, end, mem)  # episode ends at the time limit T
        rs.append(np.asarray(o.reward(st, b)))
        log_q = np.asarray(o.disc.log_q(st.disc.params, o.disc.features(obs, obs, mem), b.z))
    np.testing.assert_allclose(rs[0], np.where(end, log_q, 0.0), rtol=1e-6)
    np.testing.assert_allclose(rs[1], np.where(end, log_q + np.log(2), 0.0), rtol=1e-6)  # K_init 2


def test_option_ends_are_learned_from_the_newest_by_default():
    """--end-buffer-size 0 (auto): VALOR, VIC and the proposal keep the newest max(64, 2·num_envs)
    option ends (each env's last two: VALOR's and VIC's on-policy updates), the controller's
    off-policy meta-Q 10000 segments; a size given wins."""
    from jaxskills.objectives.options import from_config
    from jaxskills.train.config import end_buffer_rows, make_config

    def rows(**kw):
        cfg = make_config("demo", "maze_open", **kw)
        validate(cfg)
        o = from_config(cfg, 2)
        n = o.init(jax.random.PRNGKey(0)).ends.capacity
        assert n == end_buffer_rows(cfg) == o.spec.end_buffer_size == o.end_rows  # run_info.json's
        return n

    assert make_config("demo", "maze_open", algo="valor").end_buffer_size == 0
    assert rows(algo="valor") == 64  # demo: 32 envs
    assert rows(algo="valor", num_envs=512) == 1024
    assert rows(algo="valor", end_buffer_size=5000) == 5000
    assert rows(algo="vic", option_length=10) == rows(algo="proposal", option_length=10) == 64
    from jaxskills.objectives.registry import make_objective
    ctl = make_config("demo", "maze_open", algo="controller")
    assert end_buffer_rows(ctl) == make_objective(ctl, 2).end_rows == 10_000
    assert from_config(make_config("demo", "maze_open"), 2).end_rows == 0  # DIAYN keeps no option ends
    for bad, msg in ((-1, "--end-buffer-size must be >= 0 (0: auto), got -1"),
                     (16, "--end-buffer-size (16) must be 0 (auto) or >= --num-envs (32)")):
        with pytest.raises(ValueError, match=re.escape(msg)):
            validate(make_config("demo", "maze_open", algo="valor", end_buffer_size=bad))


def test_valor_curriculum_grows_k_by_the_formula():
    o = OptionObjective(OptionSpec(50, disc_input="trajectory", curriculum="valor", k_init=2,
                                   episode_length=20, traj_points=4, lstm_hidden=4), 2)
    st = o.init(jax.random.PRNGKey(0))
    step = jax.jit(o.curriculum_step)
    hi = {"fresh_log_q": jnp.log(0.86) + 1e-4, "fresh_ends": 3.0, "updates": 1.0, "end_ready": 1.0}
    lo = dict(hi, fresh_log_q=jnp.log(0.86) - 1e-4)
    assert int(step(st, lo).k) == 2  # below log 0.86: K unchanged
    assert int(step(st, dict(hi, end_ready=0.5)).k) == 2  # not a full batch of episodes yet
    assert int(step(st, dict(hi, fresh_ends=0.0)).k) == 2  # no episode ended this interval
    ks, want, k = [], [], 2
    for _ in range(9):
        st = step(st, hi)
        k = min(int(1.5 * k + 1), 50)
        ks.append(int(st.k))
        want.append(k)
    assert ks == want == [4, 7, 11, 17, 26, 40, 50, 50, 50], ks
    st = st.replace(k=jnp.asarray(7, jnp.int32))  # contexts uniform among the first K only
    z = o.sample_option(st, jax.random.PRNGKey(1), jnp.zeros((4000, 2)))
    assert set(np.unique(z).tolist()) == set(range(7))
    np.testing.assert_allclose(o.log_prior(st, None, z[:3]), -np.log(7), rtol=1e-6)
    assert int(next_k(jnp.asarray(3), 0.0, 50)) == 5


def test_diayn_has_no_option_end_metrics():
    """DIAYN (one option an episode, no end rows) logs no fresh_* metrics: its program is unchanged."""
    o = Trainer(tiny(algo="diayn")).objective
    assert not o.uses_ends and o.nan_metrics == () and o.step_stats(None, None) == {}
    assert o.interval_metrics(None, {}) == {}


@pytest.mark.parametrize("algo,ends", [("valor", 16), ("vic", 64), ("proposal", 64)])
def test_fresh_metrics_score_each_option_end_as_it_ends(algo, ends):
    """fresh_log_q / fresh_acc (VALOR's curriculum gate: E[log P_D(c|τ)]) are the mean over the
    interval's option ends, each scored by the discriminator of the step it ended in (before it
    trains on the row), not over the end buffer (older rows, already fit); rows that do not end
    count nothing. T = 20: VALOR ends once per episode, VIC (k = 5) four times."""
    T = 20
    cfg = tiny(algo=algo, env="maze_open", num_envs=16, episode_length=T, traj_points=4, lstm_hidden=4,
               batch_size=16, min_replay=16, num_skills=2, curriculum_k_init=2, log_every=16 * T,
               option_length=5)
    tr = Trainer(cfg)
    o = tr.objective
    ts = tr.init()
    if o.prior_net:  # a prior that is not uniform at init (its last layer starts at 0), so that it has a guess
        noisy = jax.tree.map(lambda x: x + jax.random.normal(jax.random.PRNGKey(9), x.shape), ts.obj.prior.params)
        ts = ts.replace(obj=ts.obj.replace(prior=ts.obj.prior.replace(params=noisy)))
    step = jax.jit(lambda ts, k: train_step.transition(tr.spec, ts, k))
    want, hits, mi, phits = [], [], [], []
    got = {"fresh_sum": 0.0, "fresh_hits": 0.0, "fresh_n": 0.0, "fresh_mi_sum": 0.0, "fresh_prior_hits": 0.0}
    for i in range(T + 2):  # (all 16 envs in step)
        env, opt, t, _ = step(ts, jax.random.PRNGKey(i))
        st = o.step_stats(ts.obj, t)
        got = {k: got[k] + float(st[k]) for k in got}
        end = np.asarray(t.option_end | t.terminated)
        if end.any():
            x = o.disc.features(t.s0, t.next_obs, t.memory)
            want += np.asarray(o.disc.log_q(ts.obj.disc.params, x, t.z))[end].tolist()
            hits += (np.argmax(o.disc.log_probs(ts.obj.disc.params, x), -1) == np.asarray(t.z))[end].tolist()
            log_p = (np.asarray(o.prior_net.log_probs(ts.obj.prior.params, t.s0)) if o.prior_net
                     else np.log(np.full((16, 2), 0.5)))[np.arange(16), np.asarray(t.z)]
            mi += (np.asarray(o.disc.log_q(ts.obj.disc.params, x, t.z)) - log_p)[end].tolist()
            lp_all = (np.asarray(o.prior_net.log_probs(ts.obj.prior.params, t.s0)) if o.prior_net
                      else np.log(np.full((16, 2), 0.5)))  # (uniform: the first option is the guess)
            phits += (np.argmax(lp_all, -1) == np.asarray(t.z))[end].tolist()
            t_end, guess = t, jnp.asarray(np.argmax(lp_all, -1), jnp.int32)
        ts = ts.replace(env=env, opt=opt)
    assert got["fresh_n"] == len(want) == ends
    assert 0 < np.mean(hits) < 1  # (the accuracy check below can fail)
    m = o.interval_metrics(ts.obj, got)
    np.testing.assert_allclose(m["fresh_log_q"], np.mean(want), rtol=1e-5)
    np.testing.assert_allclose(m["fresh_acc"], np.mean(hits), rtol=1e-6)
    np.testing.assert_allclose(m["fresh_mi_bits"], np.mean(mi) / np.log(2), rtol=1e-5)  # VIC: learned p^C
    assert 0 < np.mean(phits) < 1
    np.testing.assert_allclose(m["fresh_prior_acc"], np.mean(phits), rtol=1e-6)
    n_end = float(jnp.sum(t_end.option_end | t_end.terminated))  # Ω the prior's guess on every row, then never
    for z, want_hits in ((guess, n_end), (1 - guess, 0.0)):
        assert float(o.step_stats(ts.obj, t_end.replace(z=z))["fresh_prior_hits"]) == want_hits
    assert float(m["fresh_ends"]) == ends
    none = o.interval_metrics(ts.obj, dict.fromkeys(got, 0.0))  # no option ended: no mean, not 0
    assert float(none["fresh_ends"]) == 0 and all(np.isnan(none[k]) for k in o.nan_metrics)
    assert set(o.nan_metrics) == {"fresh_acc", "fresh_log_q", "fresh_mi_bits", "fresh_prior_acc"}
    # through the trainer: one interval (20 iterations) logs them
    out = jax.device_get(tr.chunk(ts)[1])
    assert float(out["fresh_ends"]) == ends
    assert np.isfinite(out["fresh_log_q"]) and out["fresh_log_q"] < 0


# --- a short run of every algorithm in the fused trainer --------------------------------------
RUNS = {  # chance: 1 / active options (uniform), E_s0 max p^C(Ω|s0) (learned)
    "diayn": dict(),
    "valor": dict(curriculum_k_init=4, traj_points=5),
    "vic": dict(option_length=10),
    "proposal": dict(option_length=10),
}


@pytest.mark.parametrize("algo", list(RUNS))
def test_short_run_discriminator_beats_chance(algo):
    # the fill-up (7 iterations), then 3 intervals of 187 iterations
    cfg = tiny(algo=algo, env="maze_open", num_envs=16, num_skills=4, total_steps=9000, utd=0.25,
               batch_size=128, log_every=3000, episode_length=20, hidden=(32, 32), alpha=0.02,
               disc_hidden=(32, 32), lstm_hidden=16, **RUNS[algo])
    tr = Trainer(cfg)
    assert tr.num_chunks == 3
    ts, _ = tr.fill(tr.init())
    for _ in range(tr.num_chunks):
        ts, m = tr.chunk(ts)
    m = jax.device_get(m)
    assert bool(m["finite"]) and m["updates"] > 0
    for key in ("disc_loss", "disc_acc", "prior_entropy", "effective_options", "mi_bits", "mean_option_length"):
        assert np.isfinite(m[key]), key
    o = tr.objective
    if o.prior_net:
        s0 = ts.obj.ends.data.s0[: int(ts.obj.ends.size)]
        chance = float(jnp.mean(jnp.max(jnp.exp(o.prior_logits(ts.obj, s0)), -1)))
        assert abs(float(m["mean_option_length"]) - 10) < 0.5
    else:
        chance = 1.0 / float(ts.obj.k)
    assert m["disc_acc"] > chance + 0.08, (m, chance)
    if algo == "valor":
        assert m["valor_k"] >= 4


@pytest.mark.parametrize("kw,msg", [
    (dict(algo="valor", duration="fixed", option_length=10), "--disc-input trajectory needs --duration episode"),
    (dict(algo="vic", curriculum="valor", option_length=10), "--curriculum valor needs --prior uniform"),
    (dict(algo="vic", option_length=500), "--duration fixed needs --option-length in [1, --episode-length (30)]"),
    (dict(algo="diayn", prior_entropy_coef=0.1), "--prior-entropy-coef (0.1) needs --prior learned"),
    (dict(algo="diayn", prior="sometimes"), "--prior: unknown value 'sometimes'"),
    (dict(algo="diayn", disc_passes=2.0), "--disc-passes (2) gates what trains on option-end rows"),
    (dict(algo="vic", option_length=10, disc_passes=-1.0), "--disc-passes must be >= 0"),
])
def test_invalid_switch_combinations_fail_in_one_line(kw, msg):
    with pytest.raises(ValueError) as e:
        validate(tiny(**kw))
    lines = str(e.value).splitlines()
    assert len(lines) == 1 and msg in lines[0], lines


def test_switches_compose_diayn_with_learned_prior_and_chained_options():
    """One switch at a time along the paper's axes: DIAYN + learned prior + fixed-length options
    is the proposal's objective (the same OptionObjective, not a copy)."""
    a = Trainer(tiny(algo="diayn", prior="learned", duration="fixed", option_length=10)).objective
    b = Trainer(tiny(algo="proposal", option_length=10)).objective
    assert a.spec == b.spec and a.prior_net is not None and not a.at_end and a.horizon == 10


def test_disc_passes_steps_q_and_prior_once_enough_new_option_ends_arrived():
    """--disc-passes P: VIC's q and p^C step once batch_size / P new option ends are in (here 8 / 2
    = 4), so each end row is trained on about P times; without it they step on every update."""
    from jaxskills.objectives.base import Transition
    from jaxskills.objectives.options import OptionObjective, OptionSpec

    K, obs, n = 4, 3, 8
    spec = OptionSpec(K, prior="learned", duration="fixed", disc_input="s0_sf", option_length=5,
                      hidden=(8,), batch_size=8, end_buffer_size=32, disc_passes=2.0)
    x = jax.random.normal(jax.random.PRNGKey(1), (n, obs))
    f = jnp.zeros(n, bool)
    step = lambda ends: Transition(x * 0, jnp.zeros((n, 2)), x, jnp.arange(n) % K, x * 0.5,
                                   jnp.full(n, 5, jnp.int32), jnp.zeros(n), f, f, jnp.arange(n) < ends, ())
    moved = lambda a, b: not all(bool(jnp.all(u == v)) for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    first = {}
    for passes in (2.0, 0.0):
        d = OptionObjective(dataclasses.replace(spec, disc_passes=passes), obs)
        st = d.observe(d.init(jax.random.PRNGKey(0)), step(3))  # 3 new ends: not yet 4
        s1, m1 = jax.jit(d.update)(st, None, jax.random.PRNGKey(2))
        assert moved(s1.disc, st.disc) == moved(s1.prior, st.prior) == (passes == 0), passes
        first[passes] = m1
        if passes:
            assert float(m1["end_steps"]) == 0.0 and float(s1.new_ends) == 3.0
            s2, m2 = jax.jit(d.update)(d.observe(s1, step(6)), None, jax.random.PRNGKey(3))  # 9 ≥ 4
            assert moved(s2.disc, s1.disc) and moved(s2.prior, s1.prior) and float(m2["end_steps"]) == 1.0
            assert float(s2.new_ends) == 5.0  # 9 − 4: the burst is owed one more step
            s3, m3 = jax.jit(d.update)(s2, None, jax.random.PRNGKey(4))
            assert float(m3["end_steps"]) == 1.0 and float(s3.new_ends) == 1.0 and moved(s3.disc, s2.disc)
            s4, m4 = jax.jit(d.update)(s3, None, jax.random.PRNGKey(5))
            assert float(m4["end_steps"]) == 0.0 and not moved(s4.disc, s3.disc)
            many = d.observe(d.observe(s4, step(8)), step(8))  # more ends than the buffer's 32 rows
            assert float(d.observe(d.observe(many, step(8)), step(8)).new_ends) == 32.0
        else:
            assert "end_steps" not in m1 and s1.new_ends == ()
    for k in ("disc_loss", "disc_acc", "mi_bits", "prior_loss"):  # a skipped step reports what a step would
        assert np.isfinite(float(first[0.0][k])) and np.allclose(first[2.0][k], first[0.0][k], atol=1e-6), k


@pytest.mark.parametrize("disc_input", ["trajectory", "s0_sf"])
def test_end_paid_reward_on_compacted_rows_equals_all_rows(disc_input):
    """The end-paid reward evaluates q only on the batch's ending rows; it equals evaluating every
    row and masking, with few ends (compact path) and with many (plain path)."""
    dur = "episode" if disc_input == "trajectory" else "fixed"
    o = OptionObjective(OptionSpec(4, duration=dur, disc_input=disc_input, option_length=20,
                                   episode_length=100, traj_points=5, hidden=(16,), lstm_hidden=8), 3)
    st = o.init(jax.random.PRNGKey(0))
    B = 64
    k = jax.random.split(jax.random.PRNGKey(1), 4)
    obs = jax.random.normal(k[0], (B, 3))
    mem = jax.vmap(o.init_memory)(obs)
    mem = jax.tree.map(lambda m: m + jax.random.normal(k[1], m.shape), mem)
    for n_end in (3, 40):  # 3 <= slots (compact), 40 > slots (all rows)
        # few ends away from row 0 (an empty slot must not write anywhere), or many
        end = jnp.arange(B) % (B // n_end) == 5 if n_end < B // 2 else jnp.arange(B) < n_end
        from jaxskills.objectives.base import Transition
        f = jnp.zeros(B, bool)
        b = Transition(obs, jnp.zeros((B, 2)), obs * 2.0, jnp.arange(B) % 4, obs - 1.0, jnp.ones(B, jnp.int32),
                       jnp.zeros(B), f, f, end, mem)
        got = jax.jit(o.reward)(st, b)
        want = jnp.where(end, o._reward_rows(st, b), 0.0)
        assert (int(jnp.sum(end)) <= o._compact_rows(B)) == (n_end == 3)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
        assert bool(jnp.all((got != 0) == end))


def _option_lengths_per_interval(T, k, iters, n_intervals):
    """Mean length of the options that end in each interval of `iters` env steps (None: none
    ended), for options of k steps (None: one per episode) cut by a T-step time limit."""
    out, lengths, t = [], [], 0
    for it in range(1, iters * n_intervals + 1):
        t += 1
        if (k and t == k) or it % T == 0:  # the option's own end, or the episode's
            lengths.append(t)
            t = 0
        if it % iters == 0:
            out.append(float(np.mean(lengths)) if lengths else None)
            lengths = []
    return out


@pytest.mark.parametrize("algo,k", [("diayn", None), ("vic", 7)])
def test_mean_option_length_is_over_the_options_that_ended(algo, k):
    """30-step episodes, 10-step intervals: DIAYN's 30-step options end in every third interval
    (NaN in the others, not interval steps / max(ends, 1)); VIC's k = 7 ends at 7, 14, 21, 28 and
    the time limit cuts the fifth at 2."""
    cfg = tiny(algo=algo, num_envs=2, episode_length=30, log_every=20, total_steps=120, batch_size=16,
               min_replay=16, buffer_size=400, option_length=k or 50, num_skills=2)
    tr = Trainer(cfg)
    ts = tr.init()
    got = []
    for _ in range(tr.num_chunks):
        ts, m = tr.chunk(ts)
        v = float(m["mean_option_length"])
        got.append(None if np.isnan(v) else round(v, 4))
    want = _option_lengths_per_interval(30, k, tr.iters_per_chunk, tr.num_chunks)
    assert got == [None if w is None else round(w, 4) for w in want], (got, want)
    assert (None in got) == (k is None)


def test_mean_option_length_of_learned_terminations():
    """Learned stops (capped at 4 steps): the mean of the lengths `t` of the rows where an option
    ends by its stop action, its cap or the time limit, as the trainer sums them."""
    from jaxskills.objectives.base import mean_option_length, option_end_sums

    tr = Trainer(tiny(algo="vic", duration="learned", max_option_length=4, num_envs=16, episode_length=10))
    ts = tr.init()
    step = jax.jit(lambda ts, k: train_step.transition(tr.spec, ts, k))
    lengths, sums = [], {"option_ends": 0, "option_length_sum": 0}
    for i in range(12):
        env, opt, t, out = step(ts, jax.random.PRNGKey(i))
        end = np.asarray(t.option_end | out.done)
        lengths += np.asarray(t.t)[end].tolist()
        sums = {k: sums[k] + v for k, v in option_end_sums(t, out.done).items()}
        ts = ts.replace(env=env, opt=opt)
    assert len(set(lengths)) > 1 and max(lengths) <= 4  # stops of several lengths
    np.testing.assert_allclose(float(mean_option_length(sums)), np.mean(lengths), rtol=1e-6)
