"""The environment interface every jaxskills env implements (unbatched, pure JAX).

An `Env` is stateless; its state is an `EnvState` PyTree. `step` never resets:
auto-reset, time limits and vmapping live in `jaxskills.envs.wrappers.VecEnv`, so an
env only says whether the MDP *terminated* (e.g. Hopper fell over). Time-limit
truncation is the wrapper's business, which keeps the two apart for bootstrapping.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class EnvState:
    inner: Any  # env-specific PyTree (brax pipeline state, car position, ...)
    obs: jax.Array  # [obs_size] float32
    reward: jax.Array  # [] float32, the env's own (extrinsic) reward of the last step
    terminated: jax.Array  # [] bool, true MDP termination of the last step
    # [2] float32 x-y position for coverage metrics/traces (zeros if the env has none),
    # and [] float32 forward velocity (zero if undefined).
    pos: jax.Array
    x_vel: jax.Array


class Env:
    """Base class. Subclasses set the attributes and implement `reset` and `step`."""

    name: str = "env"
    observation_size: int
    action_size: int  # continuous actions in [-1, 1]^action_size
    default_episode_length: int = 1000
    has_position: bool = False  # pos is meaningful (coverage metrics, x-y traces)
    has_renderer: bool = False  # MuJoCo rendering possible (brax envs)
    task_reward: bool = True  # a reward of its own, which finetuning and the skill controller maximise

    def reset(self, key: jax.Array) -> EnvState:
        raise NotImplementedError

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        raise NotImplementedError


def make_state(inner, obs, reward=0.0, terminated=False, pos=None, x_vel=0.0) -> EnvState:
    """Build an EnvState with canonical dtypes."""
    return EnvState(
        inner=inner,
        obs=jnp.asarray(obs, jnp.float32),
        reward=jnp.asarray(reward, jnp.float32),
        terminated=jnp.asarray(terminated, bool),
        pos=jnp.zeros(2, jnp.float32) if pos is None else jnp.asarray(pos, jnp.float32),
        x_vel=jnp.asarray(x_vel, jnp.float32),
    )
