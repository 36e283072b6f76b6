"""The one rollout scan: batched EnvStates of a base env stepped under vmap + lax.scan.

Evaluation (`train.evaluate.rollout_options`), the report's rollouts (`analysis.rollout.Roller`), the
classifier's random-action references (`analysis.classify`) and the skill controller's evaluation
(`objectives.controller.rollout`) all run `rollout`; they differ only in how they act (`act`) and
what they keep of each state (`record`).

The base env never resets (auto-reset is `VecEnv`'s): after a termination its physics goes on,
those steps are masked by `valid`, and `last` is the state where the episode ended. Evaluation
rollouts start from `eval_states(env, key, n)`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def reset_batch(env, key, n: int):
    """n initial EnvStates (batched), one per key of `split(key, n)`: as `VecEnv.reset` draws them."""
    return jax.vmap(env.reset)(jax.random.split(key, n))


def eval_states(env, key, n: int):
    """The n initial EnvStates (batched) of an evaluation rollout from `key`: drawn from the first
    half of `split(key)` as `VecEnv.reset` draws them."""
    return reset_batch(env, jax.random.split(key)[0], n)


def _rows(mask, x):
    """mask [n] broadcast against x [n, ...]."""
    return mask.reshape(mask.shape + (1,) * (x.ndim - 1))


def rollout(env, start, act, record, xs=None, steps: int | None = None, carry=()):
    """Step the batched EnvStates `start` [n] of the base env `env` for T steps.

    At step t, `act(state, carry, x) -> (action [n, A], next carry, info)`: `state` is the batched
    s_t, `carry` the actor's own (e.g. each env's time into its option; it starts as `carry`), and
    x the step's slice of `xs` (e.g. a key, or one per env: xs [T, n, 2]); `info`, a dict of
    [n, ...] arrays, is kept with the step. `record(state) -> dict` says what is kept of s_{t+1}.
    T is the length of `xs`, or `steps` where xs is None.

    Returns (rec, last). rec: {**info, **record(s_{t+1}), reward [n, T] (of the step), valid [n, T]
    (no termination before step t: the terminating step is valid, the ones after it are not)},
    each [n, T, ...]; last: the batched EnvState of each env's last valid s_{t+1} (the terminal
    state where the episode terminated, else s_T).
    """
    n = start.obs.shape[0]
    step = jax.vmap(env.step)

    def body(c, x):
        s, last, alive, ac = c
        a, ac, info = act(s, ac, x)
        s2 = step(s, a)
        rec = {**info, **record(s2), "reward": s2.reward, "valid": alive}
        last = jax.tree.map(lambda new, old: jnp.where(_rows(alive, new), new, old), s2, last)
        return (s2, last, alive & ~s2.terminated, ac), rec

    init = (start, start, jnp.ones(n, bool), carry)
    (_, last, _, _), rec = jax.lax.scan(body, init, xs, length=steps)
    return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), rec), last


def last_valid(x, valid):
    """x [n, T, ...] at each env's last valid step (valid [n, T] from `rollout`: a prefix, its first
    step always valid): the terminal step's value where the episode terminated, else step T's."""
    i = jnp.sum(valid, 1) - 1
    return x[jnp.arange(x.shape[0]), i]


def random_actor(action_size: int):
    """`rollout`'s act for uniform actions in [-1, 1]: x is one key per step (the [n, A] actions
    drawn from it at once) or one per env ([n, 2]: each env's [A] drawn from its own). The carry
    counts steps (start it at zeros(n) int32); info: option_t, that count."""

    def act(s, t, key):
        if key.ndim > 1:
            a = jax.vmap(lambda k: jax.random.uniform(k, (action_size,), minval=-1.0, maxval=1.0))(key)
        else:
            a = jax.random.uniform(key, (s.obs.shape[0], action_size), minval=-1.0, maxval=1.0)
        return a, t + 1, {"option_t": t}

    return act


def per_env_keys(keys, steps: int):
    """`rollout`'s xs of one key per env and step, [steps, n, 2]: env i's are split(keys[i], steps)."""
    return jnp.swapaxes(jax.vmap(lambda k: jax.random.split(k, steps))(keys), 0, 1)
