"""The interface between the one trainer and an option-discovery objective.

An objective is a static description (sizes, networks, optimiser) plus a PyTree state
(parameters, optimiser state, curriculum counters) that the trainer carries through `lax.scan`.
The trainer never branches on the algorithm: it asks the objective

- `prior_logits(state, s0)`: log p(Ω|s0) (uniform for DIAYN/VALOR, learned p^C for VIC);
- `option_ends(state, opt, next_obs)`: the option's own termination (never / every k / learned);
- `observe(state, transition)`: once per env step, sees the new transitions (end-row buffers);
- `init_memory`, `update_memory`: per-env memory carried with the option (VALOR's trajectory);
- `reward(state, batch, key=None)`: r_I recomputed at sample time from raw transitions (`key`:
  randomness the reward may draw, e.g. DADS's alternative skills; `reward_and_update` passes it);
- `bootstrap_mask(batch)`: where the intra-option critic may bootstrap;
- `update(state, batch, key)`: one gradient step of the discriminator / decoder / prior.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class OptionState:
    """Per-env option bookkeeping, carried in the training state next to the env state."""

    z: jax.Array  # [n] int32 current option Ω (a continuous skill space: [n, D] float32 vectors)
    s0: jax.Array  # [n, obs] observation where the option started
    t: jax.Array  # [n] int32 steps taken in the current option
    memory: Any  # objective-defined PyTree (e.g. VALOR's sampled trajectory); () if unused


@struct.dataclass
class Transition:
    """One raw env step, as stored in the replay buffer (reward is recomputed at sample time)."""

    obs: jax.Array  # s_t
    action: jax.Array
    next_obs: jax.Array  # the true s_{t+1}, never the post-reset observation
    z: jax.Array  # Ω followed at s_t
    s0: jax.Array  # where Ω started
    t: jax.Array  # steps in Ω including this one
    reward_env: jax.Array  # the env's own reward (finetuning, evaluation)
    terminated: jax.Array  # MDP termination: no bootstrap
    truncated: jax.Array  # time limit: bootstrap
    option_end: jax.Array  # Ω ended by its own rule at s_{t+1} (VIC), not by the env
    memory: Any  # memory after this step


def option_end_sums(tr: Transition, done: jax.Array) -> dict:
    """Per-iteration sums over the step's rows [num_envs] of the options that end there, by
    their own rule or the env's reset (`done`), and of their lengths (`tr.t` counts this step)."""
    end = tr.option_end | done
    return {"option_ends": jnp.sum(end), "option_length_sum": jnp.sum(jnp.where(end, tr.t, 0))}


def mean_option_length(sums: dict) -> jax.Array:
    """Mean length of the options that ended in the interval (`option_end_sums` summed over it);
    NaN where none ended (an option longer than the interval: no length is known yet)."""
    n = sums["option_ends"].astype(jnp.float32)
    return sums["option_length_sum"].astype(jnp.float32) / jnp.where(n > 0, n, jnp.nan)


class Objective:
    """Defaults implement a fixed uniform prior and options that last the whole episode."""

    num_options: int
    obs_size: int
    extra_action_size: int = 0  # policy outputs beyond the env's actions (e.g. a stop decision)
    trains_policy: bool = True  # False: the SAC policy and critics stay frozen (skill controller)
    end_rows: int = 0  # rows of option ends (or segments) the objective keeps; run_info.json records it
    nan_metrics: tuple = ()  # interval metrics NaN by design where no option ended (not a non-finite loss)

    # --- state --------------------------------------------------------------------------
    def init(self, key) -> Any:
        raise NotImplementedError

    # --- options ------------------------------------------------------------------------
    def prior_logits(self, state, s0: jax.Array) -> jax.Array:
        """log p(Ω|s0), shape s0.shape[:-1] + (K,). Default: uniform."""
        return jnp.full(s0.shape[:-1] + (self.num_options,), -jnp.log(self.num_options))

    def sample_option(self, state, key, s0: jax.Array) -> jax.Array:
        return jax.random.categorical(key, self.prior_logits(state, s0)).astype(jnp.int32)

    def option_ends(self, state, opt: OptionState, next_obs: jax.Array, action=None) -> jax.Array:
        """The option's own termination after `opt.t` steps (already counting this one);
        `action` is the full policy output, env action ⊕ `extra_action_size` extra dims."""
        return jnp.zeros(opt.t.shape, bool)

    def eval_skills(self, episodes: int) -> jax.Array:
        """The skills an evaluation rolls out, `episodes` times over: every option id 0..K−1
        ([episodes·K] int32); a continuous skill space returns fixed skill vectors [episodes·K, D]."""
        return jnp.tile(jnp.arange(self.num_options, dtype=jnp.int32), episodes)

    def init_memory(self, s0: jax.Array):
        return ()

    def update_memory(self, memory, next_obs: jax.Array, t: jax.Array):
        return memory

    def policy_input(self, obs: jax.Array, z: jax.Array, t: jax.Array) -> jax.Array:
        """What the intra-option policy and critics see: obs ⊕ one-hot(Ω)."""
        return jnp.concatenate([obs, jax.nn.one_hot(z, self.num_options, dtype=obs.dtype)], -1)

    @property
    def policy_input_size(self) -> int:
        return self.obs_size + self.num_options

    # --- learning -----------------------------------------------------------------------
    def reward(self, state, batch: Transition, key=None) -> jax.Array:
        """r_I of each row; an objective whose reward draws random numbers takes them from `key`
        (and a fixed key where None), and splits it from the one `reward_and_update` receives."""
        raise NotImplementedError

    def bootstrap_mask(self, batch: Transition) -> jax.Array:
        """1 where the critic bootstraps from s_{t+1}: not at termination or option end."""
        return 1.0 - (batch.terminated | batch.option_end).astype(jnp.float32)

    def observe(self, state, transition: Transition):
        """Called once per iteration with the [num_envs] new transitions, before the updates."""
        return state

    def update(self, state, batch: Transition, key) -> tuple[Any, dict]:
        raise NotImplementedError

    def reward_and_update(self, state, batch: Transition, key) -> tuple[jax.Array, Any, dict]:
        """What the trainer calls on each sampled batch: r_I with the current (pre-update)
        networks, then the objective's update. An objective may override it to share the
        forward pass of its discriminator between the two (same numbers, less work)."""
        r = self.reward(state, batch)
        new, m = self.update(state, batch, key)
        return r, new, m

    # --- evaluation ---------------------------------------------------------------------
    def eval_accuracy(self, state, obs: jax.Array, z: jax.Array, valid: jax.Array) -> jax.Array:
        """Per-option accuracy of the discriminator on the states of evaluation rollouts.

        obs [K, T, obs], z [K], valid [K, T] -> [K]."""
        raise NotImplementedError

    def step_stats(self, state, tr: Transition) -> dict:
        """Per-iteration sums ([] arrays) over the step's rows `tr` [num_envs], taken with the
        state before the iteration's updates; the trainer adds them up over the interval."""
        return {}

    def interval_metrics(self, state, sums: dict) -> dict:
        """Metrics of the interval from `step_stats`' sums over it, for the log and `curriculum_step`."""
        return {}

    def curriculum_step(self, state, metrics: dict):
        """Host-free hook called once per logging interval inside the compiled chunk."""
        return state
