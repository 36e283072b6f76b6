"""Evaluation rollouts of a run's skills: each option held with the deterministic policy for one
episode on the base env, from `envs.rollout.eval_states(env, key, n)` (`envs.rollout.rollout`:
no auto-reset; after a termination the physics goes on, masked by `valid`).

The run's evaluation (`evaluate`, `evaluate_seeds`: eval.json), the report's rollouts
(`analysis.rollout.Roller`) and finetuning's skill choice act through `option_actor`. `spec` is
the run's `step.Spec` (its env, SAC and objective: `Trainer.spec`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxskills.envs.rollout import eval_states, last_valid, rollout
from jaxskills.objectives.base import OptionState


def option_actor(spec, policy, obj_state, z):
    """`envs.rollout.rollout`'s act for the deterministic policy holding options z [n]; the carry
    is each env's time into its option (start it at zeros(n) int32): where the option ends by
    itself (a fixed length, a learned stop) the held option starts afresh, t = 0, as in training
    (no objective's own end reads s_{t+1}, which the actor does not see). info: option_t, that
    time when acting."""
    def act(s, t, _):
        a, t_next = _option_step(spec, policy, obj_state, s, z, t)
        return a, t_next, {"option_t": t}

    return act


def _option_step(spec, policy, obj_state, s, z, t):
    """The deterministic policy's env action in state s following z at time t into it, and the
    time after the step: 0 where the option ends by itself (a fresh option next), else t + 1."""
    obj = spec.objective
    a = spec.sac.act(policy, obj.policy_input(s.obs, z, t), None, deterministic=True)
    ends = obj.option_ends(obj_state, OptionState(z, s.obs, t + 1, ()), None, a)
    return a[..., :spec.act_size], jnp.where(ends, 0, t + 1)


def chained_actor(spec, policy, obj_state):
    """`envs.rollout.rollout`'s act for the deterministic policy with options chained as training
    chains them: a new option drawn from the prior p(Ω|s0) wherever one starts (the first step,
    and the step after an option ended by itself: s0 <- s_f), held until it ends. The carry is
    (z [n], t [n]), t each env's time into its option (start it at zeros: a fresh option; z is
    then drawn); x is one key per step. info: option (the Ω acted on) and option_t. With options
    that last the episode (DIAYN) this is one option per episode, drawn from the prior."""
    obj = spec.objective

    def act(s, carry, key):
        z, t = carry
        fresh = (t == 0).reshape(t.shape + (1,) * (z.ndim - 1))
        z = jnp.where(fresh, obj.sample_option(obj_state, key, s.obs), z)
        a, t_next = _option_step(spec, policy, obj_state, s, z, t)
        return a, (z, t_next), {"option": z, "option_t": t}

    return act


def rollout_options(spec, policy, obj_state, key, z, record_inner=False):
    """Roll out options `z` [n] with the deterministic policy for one episode, z held fixed, on the
    base env from `eval_states(env, key, n)`.

    Returns obs [n,T,obs], pos [n,T,2], x_vel [n,T] (of s_1..s_T), reward [n,T], valid [n,T] (no
    termination before step t), option_t [n,T] (steps into the current option when acting; it
    restarts from 0 where the option ends by itself) and, if `record_inner`, the env's inner states
    s_1..s_T (inner)."""
    n = z.shape[0]

    def record(s):
        rec = {"obs": s.obs, "pos": s.pos, "x_vel": s.x_vel}
        return {**rec, "inner": s.inner} if record_inner else rec

    env = spec.venv.env
    rec, _ = rollout(env, eval_states(env, key, n), option_actor(spec, policy, obj_state, z),
                     record, steps=spec.venv.episode_length, carry=jnp.zeros(n, jnp.int32))
    return rec


def evaluate(spec, policy, episodes: int, obj_state, key, metrics=None):
    """Every option for `episodes` episodes (`rollout_options`); numbers per option (the mean over
    the episodes): return, disc_acc, length, x_velocity; final_pos [K, 2] and pos [K, T, 2] of the
    first episode (final_pos: each option's last valid position, the terminal state's where the
    episode terminated); for a continuous skill space skill_vectors [K, D], the evaluated vectors
    (`Objective.eval_skills`). metrics: the caller's own, `metrics(env, rollout) -> dict` of arrays
    (rollout is `rollout_options`' dict over all options and episodes). Jit it with `episodes`
    and `metrics` static."""
    K = spec.objective.num_options
    z = spec.objective.eval_skills(episodes)
    r = rollout_options(spec, policy, obj_state, key, z)
    valid = r["valid"]
    ret = jnp.sum(r["reward"] * valid, 1)
    acc = spec.objective.eval_accuracy(obj_state, r["obs"], z, valid)
    length = jnp.sum(valid, 1)
    vel = jnp.sum(r["x_vel"] * valid, 1) / jnp.maximum(length, 1)
    per = lambda v: v.reshape(episodes, K).mean(0)
    extra = {} if metrics is None else metrics(spec.venv.env, r)
    if z.ndim == 2:  # a continuous skill space: which vectors "option k" is
        extra["skill_vectors"] = z[:K]
    return {**extra, "return": per(ret), "disc_acc": per(acc), "length": per(length.astype(jnp.float32)),
            "x_velocity": per(vel), "final_pos": last_valid(r["pos"][:K], valid[:K]), "pos": r["pos"][:K]}


def _to_py(tree):
    return jax.tree.map(lambda x: np.asarray(x).tolist(), jax.device_get(tree))


def evaluate_seeds(tr, ts, metrics=None) -> dict:
    """eval.json's numbers of a `Trainer` tr's run state ts (`Trainer.evaluate`, without pos): with
    --num-seeds S > 1, seed 0's numbers at the top level (what `jaxskills.report` shows by default)
    and every seed's under "per_seed", each from the key of its seed's lone run. metrics: as in
    `evaluate`."""
    def one(t, seed=None):
        key = None if seed is None else jax.random.PRNGKey(seed + 1)  # as a lone run
        ev = tr.evaluate(t, key=key, metrics=metrics)
        ev.pop("pos", None)
        return _to_py(ev)

    if tr.cfg.num_seeds == 1:
        return one(ts)
    per = [one(tr.seed_state(ts, i), seed) for i, seed in enumerate(tr.seeds)]
    return {**per[0], "seeds": tr.seeds, "per_seed": per}
