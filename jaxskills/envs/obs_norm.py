"""Observations normalised by fixed per-dimension statistics, as METRA's state-based protocol does
on Ant and HalfCheetah (docs/REFERENCES.md §1, "METRA, LSD and DADS").

METRA's code divides every observation by a fixed per-env mean and std, precomputed "from 10000
length-50 random rollouts (without early termination)" and written into the code as constants.
Here they are measured the same way by `random_rollout_stats` (uniform random actions in
[-1, 1]^A from the env's reset, 50 steps, termination ignored), once, before a run trains
(`Config.obs_norm_episodes`); the Trainer records them in the run's config (`obs_mean`,
`obs_std`), so a resumed run, the report and `load_skills` read the same numbers back instead of
measuring again. `NormalizedObs` wraps the env: every network (policy, critics, φ, a
discriminator) and the replay rows see (obs − mean) / std; positions and velocities (`pos`,
`x_vel`, the coverage metrics) stay in the env's own units.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxskills.envs.base import Env, EnvState

ROLLOUT_LENGTH = 50  # METRA's random rollouts for its presets: 50 steps each
MIN_STD = 1e-6  # a dimension that never moves in the rollouts (constant) is left unscaled


def random_rollout_stats(env: Env, episodes: int, length: int = ROLLOUT_LENGTH, key=None,
                         batch: int = 1000):
    """(mean, std), float64 numpy arrays [obs], of the observations s_0 .. s_length of `episodes`
    rollouts with uniform random actions (none reset early: termination is ignored), run
    `batch` episodes at a time. std below MIN_STD (a constant dimension) becomes 1. `key`: the
    rollouts' randomness (default PRNGKey(0): the statistics belong to the env, not to a seed)."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    key = jax.random.PRNGKey(0) if key is None else key

    def sums(k, n):
        k_reset, k_act = jax.random.split(k)
        s = jax.vmap(env.reset)(jax.random.split(k_reset, n))

        def step(s, k):
            a = jax.random.uniform(k, (n, env.action_size), minval=-1.0, maxval=1.0)
            s = jax.vmap(env.step)(s, a)
            return s, (s.obs, s.obs ** 2)

        _, (x, x2) = jax.lax.scan(step, s, jax.random.split(k_act, length))
        # per-episode sums over its length + 1 states in float32 (few terms); episodes add in float64
        return s.obs + x.sum(0), s.obs ** 2 + x2.sum(0)

    sums = jax.jit(sums, static_argnums=1)
    total, total_sq = 0.0, 0.0
    for i, start in enumerate(range(0, episodes, batch)):
        s1, s2 = sums(jax.random.fold_in(key, i), min(batch, episodes - start))
        total = total + np.asarray(s1, np.float64).sum(0)
        total_sq = total_sq + np.asarray(s2, np.float64).sum(0)
    count = episodes * (length + 1)
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - mean ** 2, 0.0))
    return mean, np.where(std < MIN_STD, 1.0, std)


class NormalizedObs:
    """`env` with observations (obs − mean) / std; everything else (positions, rewards,
    termination, substeps, every attribute: its name, sizes, a maze's layout) as `env` has it.
    Not an `Env` subclass, so that no class default of `Env` hides the wrapped env's attribute."""

    def __init__(self, env: Env, mean, std):
        mean, std = np.asarray(mean, np.float32), np.asarray(std, np.float32)
        if mean.shape != (env.observation_size,) or std.shape != (env.observation_size,):
            raise ValueError(f"observation statistics of {len(mean)} / {len(std)} dimensions for "
                             f"{env.name}, whose observation has {env.observation_size}")
        if not np.all(std > 0):
            raise ValueError(f"observation std must be > 0 in every dimension, got {std.tolist()}")
        self.inner_env, self.mean, self.std = env, mean, std

    def __getattr__(self, name):  # only called for what this wrapper does not define itself
        if name == "inner_env":
            raise AttributeError(name)
        return getattr(self.inner_env, name)

    def normalise(self, obs):
        return (obs - self.mean) / self.std

    def _out(self, s: EnvState) -> EnvState:
        return s.replace(obs=self.normalise(s.obs))

    def reset(self, key):
        return self._out(self.inner_env.reset(key))

    def step(self, state, action):
        return self._out(self.inner_env.step(state, action))

    # the physics in substeps (VecEnv.step_begin / substep / step_end), where the env has them
    def step_begin(self, state, action):
        return self.inner_env.step_begin(state, action)

    def substep(self, carry, action):
        return self.inner_env.substep(carry, action)

    def step_end(self, state, action, carry):
        return self._out(self.inner_env.step_end(state, action, carry))


def raw_obs(env, obs):
    """obs in the env's own units: obs · std + mean where `env` normalises (`NormalizedObs`),
    else obs itself. For what measures states in those units (the report's static poses and
    reachability thresholds, MountainCar's position-velocity traces), not for the networks."""
    if not isinstance(env, NormalizedObs):
        return obs
    return np.asarray(obs, np.float64) * env.std + env.mean
