"""Small jitted rollouts for analysis: every skill from a reset, or from given EnvStates.

Unlike `Trainer.rollout_options` (which records whole pipeline states through the auto-resetting
`VecEnv`), these step the base env (`tr.venv.env`) directly under vmap + lax.scan and record
only what the report needs, so 50 skills x 1000 steps of HalfCheetah stay a few MB:

    obs [n, T+1, obs]   states s_0..s_T         pos [n, T+1, 2]   x_vel [n, T+1]
    reward [n, T]       valid [n, T] (no termination before step t, like rollout_options)
    option_t [n, T]     steps into the held skill's current option when acting at step t
    state_valid [n, T+1] (s_t was reached: s_0 and every s_{t+1} of a valid step)
    q [n, T+1, nq], torso_pos [n, T+1, 3], torso_rot [n, T+1, 4]   (brax and Playground envs only)

and `last`, the batched EnvState of the last valid state (the terminal one where the episode
terminated, else s_T): the "settled" state that the escape tests start from. Physics goes on
after a termination (the base env never resets); those steps are masked by `valid`.
`reset_states(key, n)` draws the same initial states as `rollout_options(…, key, …)`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxskills.objectives.base import OptionState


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
        self._reset = jax.jit(lambda k, n: jax.vmap(self.env.reset)(jax.random.split(k, n)),
                              static_argnums=1)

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
        """n initial EnvStates (batched), drawn as `Trainer.rollout_options` draws them."""
        k_reset, _ = jax.random.split(key)
        return self._reset(k_reset, int(n))

    # --- the scan ---------------------------------------------------------------------------
    def _run(self, start, steps, action_fn, keys, light):
        n = start.obs.shape[0]
        sel = (lambda s: {k: v for k, v in self._select(s).items()
                          if k in ("pos", "torso_pos", "torso_rot")}) if light else self._select

        def body(carry, k):
            s, last, alive, t = carry
            a, t_next = action_fn(s, t, k)
            s2 = jax.vmap(self.env.step)(s, a)
            rec = {**sel(s2), "reward": s2.reward, "valid": alive, "option_t": t}
            keep = lambda new, old: jnp.where(alive.reshape(alive.shape + (1,) * (new.ndim - 1)),
                                              new, old)
            last = jax.tree.map(keep, s2, last)
            return (s2, last, alive & ~s2.terminated, t_next), rec

        init = (start, start, jnp.ones(n, bool), jnp.zeros(n, jnp.int32))
        (_, last, _, _), rec = jax.lax.scan(body, init, keys)
        rec = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), rec)  # [n, T, ...]
        first = sel(start)
        for k, v in first.items():
            rec[k] = jnp.concatenate([v[:, None], rec[k]], 1)  # s_0..s_T
        rec["state_valid"] = jnp.concatenate([jnp.ones((n, 1), bool), rec["valid"]], 1)
        return rec, last

    def _skills_impl(self, policy, z, start, steps, light):
        obj, sac = self.tr.objective, self.tr.sac

        def act(s, t, k):
            a = sac.act(policy, obj.policy_input(s.obs, z, t), None, deterministic=True)
            # where the option ends by itself (training's rule: a fixed length, a learned stop)
            # the held skill starts afresh, t = 0 (its time-left input back to 1)
            ends = obj.option_ends(None, OptionState(z, s.obs, t + 1, ()), None, a)
            return a[..., :self.act_size], jnp.where(ends, 0, t + 1)

        return self._run(start, steps, act, jnp.zeros((steps, 2), jnp.uint32), light)

    def _random_impl(self, start, key, steps, light):
        n = start.obs.shape[0]

        def act(s, t, k):
            return jax.random.uniform(k, (n, self.act_size), minval=-1.0, maxval=1.0), t + 1

        return self._run(start, steps, act, jax.random.split(key, steps), light)

    # --- public -----------------------------------------------------------------------------
    def skills(self, policy, z, start, steps: int, light: bool = False):
        """Deterministic rollouts of skills `z` [n] from batched EnvStates `start` [n] for
        `steps` steps (t counts from 0: a fresh option). The skill is held throughout; where its
        option stops by itself (a fixed length, or a learned stop) t restarts from 0, as after an
        option end in training. light: record only pos/torso."""
        return self._skills(policy, jnp.asarray(z, jnp.int32), start, int(steps), bool(light))

    def random(self, start, key, steps: int, light: bool = False):
        """Uniform-random-action rollouts from batched EnvStates `start` [n]."""
        return self._random(start, key, int(steps), bool(light))

    def skills_from_reset(self, policy, z, key, steps: int):
        """Every skill in `z` from fresh initial states (as `rollout_options` draws them)."""
        return self.skills(policy, z, self.reset_states(key, len(z)), steps)


def tile_states(states, reps: int):
    """[n] batched states -> [n * reps] (each state repeated `reps` times, consecutively)."""
    return jax.tree.map(lambda x: jnp.repeat(x, reps, axis=0), states)


def take_states(states, idx):
    return jax.tree.map(lambda x: x[jnp.asarray(idx)], states)
