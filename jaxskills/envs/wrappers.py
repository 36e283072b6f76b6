"""Vectorised env with time limit and auto-reset that keeps the true last observation.

Brax's own auto-reset overwrites `obs` at a done step with the reset observation; a critic or
discriminator fed that as s_{t+1} learns from a transition that never happened. `VecEnv.step`
returns the true s_{t+1} in `StepOut.next_obs` and the post-reset state separately.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxskills.envs.base import Env, EnvState
from jaxskills.envs.rollout import reset_batch


@struct.dataclass
class VecState:
    env: EnvState  # batched [num_envs, ...]
    t: jax.Array  # [num_envs] int32 steps taken in the current episode
    ep_return: jax.Array  # [num_envs] float32 running extrinsic return


@struct.dataclass
class StepOut:
    next_obs: jax.Array  # [n, obs] true s_{t+1} (before any reset)
    reward: jax.Array  # [n] extrinsic reward
    terminated: jax.Array  # [n] bool: MDP termination -> no bootstrap
    truncated: jax.Array  # [n] bool: time limit (and not terminated) -> bootstrap
    pos: jax.Array  # [n, 2] position at s_{t+1}
    x_vel: jax.Array  # [n]
    ep_return: jax.Array  # [n] return of the episode that just ended (valid where done)
    ep_length: jax.Array  # [n] its length (valid where done)

    @property
    def done(self):
        return self.terminated | self.truncated


class VecEnv:
    def __init__(self, env: Env, num_envs: int, episode_length: int):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.env = env
        self.num_envs = int(num_envs)
        self.episode_length = int(episode_length)
        self.observation_size = env.observation_size
        self.action_size = env.action_size
        self.name = env.name

    def reset(self, key: jax.Array) -> VecState:
        s = reset_batch(self.env, key, self.num_envs)
        n = self.num_envs
        return VecState(s, jnp.zeros(n, jnp.int32), jnp.zeros(n, jnp.float32))

    def step(self, vs: VecState, action: jax.Array, key: jax.Array):
        """Step all envs; reset the done ones. Returns (new VecState, StepOut)."""
        return self._after_step(vs, jax.vmap(self.env.step)(vs.env, action), key)

    # the same step in parts, for envs that step their physics in substeps (`Env.n_substeps`):
    # step_end(vs, a, substep^n(step_begin(vs, a)), key) == step(vs, a, key); the trainer runs the
    # substeps inside its update loop (--schedule interleave), where a GPU may run them beside the
    # updates
    @property
    def n_substeps(self) -> int:
        return int(getattr(self.env, "n_substeps", 0))

    def step_begin(self, vs: VecState, action: jax.Array):
        return jax.vmap(self.env.step_begin)(vs.env, action)

    def substep(self, carry, action: jax.Array):
        return jax.vmap(self.env.substep)(carry, action)

    def step_end(self, vs: VecState, action: jax.Array, carry, key: jax.Array):
        return self._after_step(vs, jax.vmap(self.env.step_end)(vs.env, action, carry), key)

    def _after_step(self, vs: VecState, s, key: jax.Array):
        t = vs.t + 1
        terminated = s.terminated
        truncated = (t >= self.episode_length) & ~terminated
        done = terminated | truncated
        ep_ret = vs.ep_return + s.reward
        out = StepOut(s.obs, s.reward, terminated, truncated, s.pos, s.x_vel, ep_ret, t)

        def reset_done(s):
            fresh = reset_batch(self.env, key, self.num_envs)

            def pick(a, b):
                m = done.reshape(done.shape + (1,) * (a.ndim - 1))
                return jnp.where(m, a, b)

            return jax.tree.map(pick, fresh, s)

        # a batch-level cond: the (costly) reset runs only on steps where some env is done
        s = jax.lax.cond(jnp.any(done), reset_done, lambda s: s, s)
        new = VecState(s, jnp.where(done, 0, t), jnp.where(done, 0.0, ep_ret))
        return new, out
