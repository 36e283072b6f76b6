"""The one rollout scan (`jaxskills.envs.rollout`) that evaluation, the report, the classifier and
the skill controller share: what it keeps of a terminated episode."""
import jax
import jax.numpy as jnp
import numpy as np

from jaxskills.envs import register
from jaxskills.envs.base import Env, make_state
from jaxskills.envs.rollout import last_valid, per_env_keys, random_actor, reset_batch, rollout
from tests.conftest import Counter, tiny


class WalkStop(Env):
    """x grows by 1 a step whatever the action; terminates at x >= 3 (pos = (x, 0))."""

    name = "test_walk_stop"
    observation_size, action_size, default_episode_length = 1, 1, 7
    has_position = True

    def reset(self, key):
        return make_state(jnp.zeros(()), jnp.zeros(1), pos=jnp.zeros(2))

    def step(self, s, a):
        x = s.inner + 1
        return make_state(x, x[None], 1.0, x >= 3, pos=jnp.stack([x, 0.0]))


register("test_walk_stop", lambda backend: WalkStop())


def counting_actor(s, t, x):
    """action 0; the carry counts steps; keeps the step's x and count."""
    n = s.obs.shape[0]
    return jnp.zeros((n, 1)), t + 1, {"x": jnp.broadcast_to(x, (n,)), "count": t}


def test_valid_and_last_stop_at_each_envs_termination():
    env = Counter()  # obs [t, tag], terminates once t reaches 4
    start = reset_batch(env, jax.random.PRNGKey(0), 2)
    start = start.replace(inner=jnp.array([0.0, 2.0]), obs=jnp.array([[0.0, 1.0], [2.0, 1.0]]))
    xs = jnp.arange(7.0)
    rec, last = rollout(env, start, counting_actor, lambda s: {"t": s.obs[:, 0]}, xs,
                        carry=jnp.zeros(2, jnp.int32))
    # env 0 reaches t = 4 at step 3, env 1 (from t = 2) at step 1: those steps are valid, later ones not
    np.testing.assert_array_equal(rec["valid"], [[1, 1, 1, 1, 0, 0, 0], [1, 1, 0, 0, 0, 0, 0]])
    # the base env never resets: the physics goes on after the termination
    np.testing.assert_array_equal(rec["t"], [[1, 2, 3, 4, 5, 6, 7], [3, 4, 5, 6, 7, 8, 9]])
    np.testing.assert_array_equal(rec["reward"], np.ones((2, 7)))
    # last: the terminal state (t = 4 for both), not s_T (7 and 9)
    np.testing.assert_array_equal(last.inner, [4.0, 4.0])
    assert bool(jnp.all(last.terminated))
    np.testing.assert_array_equal(last_valid(rec["t"], rec["valid"]), [4.0, 4.0])
    # the actor's info and carry, per step, [n, T]
    np.testing.assert_array_equal(rec["x"], [np.arange(7.0)] * 2)
    np.testing.assert_array_equal(rec["count"], [np.arange(7)] * 2)


def test_without_termination_last_is_the_final_state():
    env = Counter()
    env.stop = 100
    start = reset_batch(env, jax.random.PRNGKey(0), 3)
    act = lambda s, c, x: (jnp.zeros((3, 1)), c, {})  # no xs: x is None
    rec, last = rollout(env, start, act, lambda s: {"t": s.obs[:, 0]}, steps=5)
    assert bool(jnp.all(rec["valid"])) and rec["t"].shape == (3, 5)
    np.testing.assert_array_equal(last.inner, [5.0] * 3)
    np.testing.assert_array_equal(last_valid(rec["t"], rec["valid"]), rec["t"][:, -1])


def test_random_actor_draws_from_one_key_or_one_per_env():
    n, A, T = 3, 2, 4
    s = reset_batch(Counter(), jax.random.PRNGKey(0), n)
    k = jax.random.PRNGKey(1)
    a, t, info = random_actor(A)(s, jnp.zeros(n, jnp.int32), k)
    np.testing.assert_array_equal(a, jax.random.uniform(k, (n, A), minval=-1.0, maxval=1.0))
    np.testing.assert_array_equal(t, [1] * n)
    np.testing.assert_array_equal(info["option_t"], [0] * n)
    keys = per_env_keys(jax.random.split(k, n), T)
    assert keys.shape == (T, n, 2)
    np.testing.assert_array_equal(keys[:, 1], jax.random.split(jax.random.split(k, n)[1], T))
    a, _, _ = random_actor(A)(s, jnp.zeros(n, jnp.int32), keys[2])
    for i in range(n):
        np.testing.assert_array_equal(a[i], jax.random.uniform(keys[2, i], (A,), minval=-1.0, maxval=1.0))


def test_evaluation_starts_as_the_vec_env_resets_and_ends_at_the_terminal_state():
    """`Trainer.evaluate`'s final_pos is the last valid position: the auto-resetting VecEnv would
    have been back at x = 1 (reset after x = 3 at step 3, again after step 6) by the time limit."""
    from jaxskills.envs.rollout import eval_states
    from jaxskills.train.trainer import Trainer

    tr = Trainer(tiny(env="test_walk_stop", num_envs=2, num_skills=3, episode_length=7, eval_episodes=1))
    key = jax.random.PRNGKey(4)
    want = tr.venv.reset(jax.random.split(key)[0]).env
    got = eval_states(tr.venv.env, key, tr.cfg.num_envs)
    assert all(bool(jnp.all(a == b)) for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(got)))
    ev = tr.evaluate(tr.init())
    np.testing.assert_array_equal(ev["final_pos"], [[3.0, 0.0]] * 3)
    np.testing.assert_array_equal(ev["length"], [3.0] * 3)
    np.testing.assert_array_equal(ev["return"], [3.0] * 3)
