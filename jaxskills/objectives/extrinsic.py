"""Plain SAC on the env's own reward, with the option input held at one fixed skill.

Used for the "SAC alone learns" check and for finetuning a discovered skill (DIAYN §4.2 of
Eysenbach et al.: fix the best skill z*, continue SAC on the task reward). The policy input keeps
the one-hot(z) of all K skills so a skill's networks load unchanged.
"""
from __future__ import annotations

import jax.numpy as jnp

from jaxskills.objectives.base import Objective


class Extrinsic(Objective):
    def __init__(self, num_options: int, obs_size: int, skill: int = 0, reward_scale: float = 1.0):
        if not 0 <= skill < num_options:
            raise ValueError(f"--fixed-skill must be in [0, {num_options - 1}], got {skill}")
        self.num_options, self.obs_size = num_options, obs_size
        self.skill, self.reward_scale = skill, reward_scale

    def init(self, key):
        return ()

    def prior_logits(self, state, s0):
        onehot = jnp.arange(self.num_options) == self.skill
        return jnp.broadcast_to(jnp.where(onehot, 0.0, -jnp.inf), s0.shape[:-1] + (self.num_options,))

    def reward(self, state, batch):
        return self.reward_scale * batch.reward_env

    def bootstrap_mask(self, batch):
        return 1.0 - batch.terminated.astype(jnp.float32)

    def update(self, state, batch, key):
        return state, {}

    def eval_accuracy(self, state, obs, z, valid):
        return jnp.full(z.shape, jnp.nan)
