"""Small jitted rollouts for analysis: every skill from a reset, or from given EnvStates.

The scan is `envs.rollout.rollout` (as `train.evaluate.rollout_options`'), on the base env
(`tr.venv.env`), recording only what the report needs, so 50 skills x 1000 steps of HalfCheetah
stay a few MB:

    obs [n, T+1, obs]   states s_0..s_T         pos [n, T+1, 2]   x_vel [n, T+1]
    reward [n, T]       valid [n, T] (no termination before step t, like rollout_options)
    option_t [n, T]     steps into the held skill's current option when acting at step t
    option [n, T]       the option acted on at step t (`chained`: options drawn from the prior)
    state_valid [n, T+1] (s_t was reached: s_0 and every s_{t+1} of a valid step)
    q [n, T+1, nq], torso_pos [n, T+1, 3], torso_rot [n, T+1, 4]   (brax and Playground envs only)

and `last`, the batched EnvState of the last valid state (the terminal one where the episode
terminated, else s_T): the "settled" state that the escape tests start from. Physics goes on
after a termination (the base env never resets); those steps are masked by `valid`.
`reset_states(key, n)` draws the same initial states as `rollout_options(…, key, …)`
(`envs.rollout.eval_states`).
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from jaxskills.envs.rollout import eval_states, random_actor, rollout
from jaxskills.train.evaluate import chained_actor, option_actor


def has_torso(env) -> bool:
    """True for envs with MuJoCo bodies: a brax pipeline state (q and body transforms x) or an
    env with `torso_record` (MuJoCo Playground's mjx.Data)."""
    return bool(getattr(env, "has_renderer", False))


class Roller:
    """Jitted rollouts of a `Trainer`'s policy (deterministic) or of uniform random actions.

    `torso`: index into the pipeline state's bodies (`x.pos[torso]`; 0 = MuJoCo body 1, the
    torso of the locomotion envs).
    """

    def __init__(self, tr, torso: int = 0):
        self.tr, self.env, self.torso = tr, tr.venv.env, int(torso)
        self.act_size = tr.act_size
        self._skills = jax.jit(self._skills_impl, static_argnums=(3, 4))
        self._random = jax.jit(self._random_impl, static_argnums=(2, 3))
        self._chained = jax.jit(self._chained_impl, static_argnums=(4,))
        self._reset = jax.jit(partial(eval_states, self.env), static_argnums=1)

    # --- what is recorded -------------------------------------------------------------------
    def _select(self, s):
        rec = {"obs": s.obs, "pos": s.pos, "x_vel": s.x_vel}
        if has_torso(self.env):
            if hasattr(self.env, "torso_record"):  # an env that says where its pose is (Playground's mjx.Data)
                rec.update(self.env.torso_record(s.inner, self.torso))
            else:  # a brax pipeline state
                rec["q"] = s.inner.q
                rec["torso_pos"] = s.inner.x.pos[..., self.torso, :]
                rec["torso_rot"] = s.inner.x.rot[..., self.torso, :]
        return rec

    def reset_states(self, key, n: int):
        """n initial EnvStates (batched), drawn as `train.evaluate.rollout_options` draws them."""
        return self._reset(key, int(n))

    # --- the scan ---------------------------------------------------------------------------
    def _run(self, start, steps, act, keys, light, carry=None):
        n = start.obs.shape[0]
        sel = (lambda s: {k: v for k, v in self._select(s).items()
                          if k in ("pos", "torso_pos", "torso_rot")}) if light else self._select
        carry = jnp.zeros(n, jnp.int32) if carry is None else carry  # the actor's: time into the option
        rec, last = rollout(self.env, start, act, sel, keys, steps, carry)
        for k, v in sel(start).items():
            rec[k] = jnp.concatenate([v[:, None], rec[k]], 1)  # s_0..s_T
        rec["state_valid"] = jnp.concatenate([jnp.ones((n, 1), bool), rec["valid"]], 1)
        return rec, last

    def _skills_impl(self, policy, z, start, steps, light):
        return self._run(start, steps, option_actor(self.tr.spec, policy, None, z), None, light)

    def _chained_impl(self, policy, obj_state, start, key, steps):
        z0 = self.tr.objective.sample_option(obj_state, key, start.obs)  # a placeholder: drawn anew at t = 0
        return self._run(start, steps, chained_actor(self.tr.spec, policy, obj_state),
                         jax.random.split(key, steps), False, (z0, jnp.zeros(start.obs.shape[0], jnp.int32)))

    def _random_impl(self, start, key, steps, light):
        return self._run(start, steps, random_actor(self.act_size), jax.random.split(key, steps), light)

    # --- public -----------------------------------------------------------------------------
    def skills(self, policy, z, start, steps: int, light: bool = False):
        """Deterministic rollouts of skills `z` from batched EnvStates `start` [n] for `steps`
        steps (t counts from 0: a fresh option): z [n] integer skills, or [n, D] skill vectors of
        a continuous skill space. The skill is held throughout; where its option stops by itself
        (a fixed length, or a learned stop) t restarts from 0, as after an option end in
        training. light: record only pos/torso."""
        return self._skills(policy, skill_array(z), start, int(steps), bool(light))

    def chained(self, policy, obj_state, start, key, steps: int):
        """Deterministic rollouts from batched EnvStates `start` [n] with options chained as in
        training (`train.evaluate.chained_actor`: each new option drawn from the prior, with the
        objective's state `obj_state`); rec adds option [n, T], the option acted on at step t."""
        return self._chained(policy, obj_state, start, key, int(steps))

    def random(self, start, key, steps: int, light: bool = False):
        """Uniform-random-action rollouts from batched EnvStates `start` [n]."""
        return self._random(start, key, int(steps), bool(light))

    def skills_from_reset(self, policy, z, key, steps: int):
        """Every skill in `z` from fresh initial states (as `rollout_options` draws them)."""
        return self.skills(policy, z, self.reset_states(key, len(z)), steps)


def skill_array(z):
    """z as a rollout holds it: int32 skill ids, or float32 skill vectors [n, D]."""
    z = jnp.asarray(z)
    return z.astype(jnp.int32) if jnp.issubdtype(z.dtype, jnp.integer) else z.astype(jnp.float32)


def tile_states(states, reps: int):
    """[n] batched states -> [n * reps] (each state repeated `reps` times, consecutively)."""
    return jax.tree.map(lambda x: jnp.repeat(x, reps, axis=0), states)


def take_states(states, idx):
    return jax.tree.map(lambda x: x[jnp.asarray(idx)], states)
