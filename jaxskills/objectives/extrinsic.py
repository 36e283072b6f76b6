"""Plain SAC on the env's own reward, with the option input held at one fixed skill.

Used for the "SAC alone learns" check and for finetuning a discovered skill (DIAYN §4.2 of
Eysenbach et al.: fix the best skill z*, continue SAC on the task reward). The policy input keeps
the one-hot(z) of all K skills so a skill's networks load unchanged; with `inputs` (the objective
the skills were trained with, see `skill_inputs`) it is exactly that objective's input (e.g. VIC's
time left in the option) and action size (a learned stop decision, then ignored).

With `skill_every` k > 0 the skill is not held: a uniformly random one is drawn at every reset and
every k steps, as URLB fine-tunes its skill agents (rll-research/url_benchmark: `finetune.py` calls
`agent.init_meta()` at each episode start and `agent.update_meta()` every step, and
`agent/diayn.py:update_meta` draws a new uniformly random one-hot skill every
`update_skill_every_step` = 50 steps, `agent/diayn.yaml`). The policy then learns the task reward
under every skill's input. The critic bootstraps across a skill switch with the row's own skill
(URLB's replay rows carry the skill of s_t for s_{t+1} too); only termination cuts it.

Over a continuous skill space (`--skills continuous`, the skills of a METRA / LSD / DADS run) the
policy sees obs ⊕ z and the held skill is a unit vector: `skill_vector` (scaled to unit length,
as every skill the policy trained on), or else row `skill` of the K evaluated vectors
(`skill_vectors.fixed_skill_set`). Evaluation rolls out those K vectors with the held one in row
`skill`, so that eval.json's `return[skill]` is the held skill's, as for discrete skills. With
`skill_every` k > 0 a vector is drawn from the skills' prior (N(0, I) at unit length) at every
reset and every k steps: URLB's random skills in a continuous space.
"""
from __future__ import annotations

import jax.numpy as jnp

from jaxskills.objectives.base import Objective
from jaxskills.objectives.options import from_config
from jaxskills.objectives.skill_vectors import ContinuousSkills, unit


def skill_inputs(cfg, obs_size):
    """The option objective of `cfg`'s switches (diayn's where all are "auto"), used only for its
    policy input and extra action dims: what skills trained with those switches see and output;
    over a continuous skill space (`cfg.skills`), that space (`skill_vectors.ContinuousSkills`)."""
    if cfg.skills == "continuous":
        return ContinuousSkills(cfg.num_skills, obs_size, cfg.skill_dim or 2)
    return from_config(cfg, obs_size)


class Extrinsic(Objective):
    def __init__(self, num_options: int, obs_size: int, skill: int = 0, reward_scale: float = 1.0,
                 inputs: Objective | None = None, skill_every: int = 0, skill_vector=()):
        if not 0 <= skill < num_options:
            raise ValueError(f"--fixed-skill must be in [0, {num_options - 1}], got {skill}")
        self.num_options, self.obs_size = num_options, obs_size
        self.skill, self.reward_scale, self.inputs = skill, reward_scale, inputs
        self.skill_every = int(skill_every)
        self.extra_action_size = inputs.extra_action_size if inputs else 0
        self.continuous = isinstance(inputs, ContinuousSkills)
        self.skill_vector = tuple(skill_vector)

    def init(self, key):
        return ()

    # --- a continuous skill space ------------------------------------------------------------
    def held_vector(self):
        """The skill vector held [D]: `skill_vector` at unit length, or row `skill` of the
        evaluated vectors."""
        if self.skill_vector:
            return unit(jnp.asarray(self.skill_vector, jnp.float32))
        return self.inputs.eval_skills(1)[self.skill]

    def sample_option(self, state, key, s0):
        if not self.continuous:
            return super().sample_option(state, key, s0)
        if self.skill_every > 0:  # URLB: a random skill, from the skills' prior
            return self.inputs.sample_option(state, key, s0)
        return jnp.broadcast_to(self.held_vector(), s0.shape[:-1] + (self.inputs.skill_dim,))

    def eval_skills(self, episodes: int):
        if not self.continuous:
            return super().eval_skills(episodes)
        z = self.inputs.eval_skills(1)
        if self.skill_every == 0:
            z = z.at[self.skill].set(self.held_vector())
        return jnp.tile(z, (episodes, 1))

    def prior_logits(self, state, s0):
        if self.skill_every > 0:  # URLB: a uniformly random skill
            return super().prior_logits(state, s0)
        onehot = jnp.arange(self.num_options) == self.skill
        return jnp.broadcast_to(jnp.where(onehot, 0.0, -jnp.inf), s0.shape[:-1] + (self.num_options,))

    def option_ends(self, state, opt, next_obs, action=None):
        if self.skill_every > 0:  # a new random skill every k steps
            return opt.t >= self.skill_every
        return super().option_ends(state, opt, next_obs, action)

    def policy_input(self, obs, z, t):
        return self.inputs.policy_input(obs, z, t) if self.inputs else super().policy_input(obs, z, t)

    @property
    def policy_input_size(self):
        return self.inputs.policy_input_size if self.inputs else super().policy_input_size

    def reward(self, state, batch):
        return self.reward_scale * batch.reward_env

    def bootstrap_mask(self, batch):
        return 1.0 - batch.terminated.astype(jnp.float32)

    def update(self, state, batch, key):
        return state, {}

    def eval_accuracy(self, state, obs, z, valid):
        return jnp.full(z.shape[:1], jnp.nan)  # one per rollout (z [n] ids or [n, D] vectors)
