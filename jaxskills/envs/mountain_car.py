"""MountainCarContinuous in pure JAX, matching gymnasium's `MountainCarContinuous-v0`.

State (position, velocity); obs = state. Reward 100 on reaching the goal (position >= 0.45,
velocity >= 0), which terminates, minus 0.1 * action^2 (of the *unclipped* action, as gym).
Reset: position ~ U[-0.6, -0.4], velocity 0. Gym's time limit is 999 steps.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxskills.envs import register
from jaxskills.envs.base import Env, EnvState, make_state

MIN_POS, MAX_POS, MAX_SPEED = -1.2, 0.6, 0.07
GOAL_POS, GOAL_VEL, POWER = 0.45, 0.0, 0.0015


class MountainCar(Env):
    name = "mountain_car"
    observation_size = 2
    action_size = 1
    default_episode_length = 999
    has_position = True  # pos = (position, 0), x_vel = velocity

    def _state(self, p, v, reward=0.0, terminated=False):
        return make_state(jnp.stack([p, v]), jnp.stack([p, v]), reward, terminated,
                          jnp.stack([p, jnp.zeros_like(p)]), v)

    def reset(self, key: jax.Array) -> EnvState:
        p = jax.random.uniform(key, (), jnp.float32, -0.6, -0.4)
        return self._state(p, jnp.zeros((), jnp.float32))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        p, v = state.inner[0], state.inner[1]
        a = jnp.asarray(action, jnp.float32).reshape(-1)[0]
        force = jnp.clip(a, -1.0, 1.0)
        v = jnp.clip(v + force * POWER - 0.0025 * jnp.cos(3 * p), -MAX_SPEED, MAX_SPEED)
        p = jnp.clip(p + v, MIN_POS, MAX_POS)
        v = jnp.where((p == jnp.float32(MIN_POS)) & (v < 0), 0.0, v)
        done = (p >= GOAL_POS) & (v >= GOAL_VEL)
        reward = jnp.where(done, 100.0, 0.0) - 0.1 * a**2
        return self._state(p, v, reward, done)


register("mountain_car", lambda backend=None: MountainCar())
