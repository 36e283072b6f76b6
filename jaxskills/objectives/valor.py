"""VALOR (Achiam et al. 2018): the parts.

VALOR is the preset (prior=uniform with the K curriculum, duration=episode,
disc_input=trajectory) of `jaxskills.objectives.options.OptionObjective`:

- a context c ~ uniform over the first K of K_max contexts, held for the whole episode;
- a decoder P_D(c|τ) (`TrajectoryDecoder`): a bidirectional LSTM over N equally spaced state
  differences s_{(j+1)k} − s_{jk}, k = T // N (no actions), trained by cross-entropy;
- reward log P_D(c|τ), the VALOR paper's (the `valor` preset's default; --add-log-p adds
  − log p(c) = log K, the MI form of the other presets), paid on the episode's last transition;
- the curriculum (`next_k`): K ← min(int(1.5 K + 1), K_max) when E[log P_D(c|τ)] ≥ log 0.86, the
  expectation over the logging interval's own episodes (as VALOR's epoch of on-policy
  trajectories), each scored by the decoder as the episode ended, before training on it (the
  reward it earned), not over the off-policy end buffer, whose rows the decoder has fit
  (`OptionObjective.step_stats`, `interval_metrics`: the metric `fresh_log_q`);
- the decoder trains on the newest episodes only: an end buffer of max(64, 2·num_envs) rows by
  default (`presets.end_buffer_rows`), the off-policy stand-in for VALOR's epoch of on-policy
  trajectories; one holding all of a short run's episodes is memorised (disc_acc 0.99 on it,
  fresh_acc at chance) and K never grows (docs/PERFORMANCE.md).

The N+1 points s_0, s_k, …, s_Nk of the current episode are the option memory (`init_memory`,
`update_memory`); every Transition stores the memory after its step, so the episode-end row
carries the whole sampled trajectory. After an early termination at step t the points past t
stay at s_t (their differences are 0). Deviation from the paper: SAC instead of VPG
(docs/REFERENCES.md §1); the critic sees obs ⊕ c ⊕ time-left but not the trajectory so far, so
the episode-end reward is not Markov in its input (the VPG of the paper needed no critic).
"""
from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

from jaxskills.objectives.classifier import Classifier


class BiLSTM(nn.Module):
    """[..., N, F] → K logits: bidirectional LSTM, outputs averaged over the N steps, then linear."""

    hidden: int
    out: int
    unroll: int = 1  # steps of the time loop unrolled (N is small: unrolling it all lets XLA fuse)

    @nn.compact
    def __call__(self, x):
        lead = x.shape[:-2]
        x = x.reshape((-1,) + x.shape[-2:])
        h = nn.Bidirectional(nn.RNN(nn.OptimizedLSTMCell(self.hidden), unroll=self.unroll),
                             nn.RNN(nn.OptimizedLSTMCell(self.hidden), unroll=self.unroll))(x)
        return nn.Dense(self.out)(jnp.mean(h, 1)).reshape(lead + (self.out,))


class TrajectoryDecoder(Classifier):
    """P_D(c|τ) on the N differences of the sampled points (memory [N+1, obs])."""

    def __init__(self, obs_size, num_options, episode_length, num_points, hidden, lr):
        super().__init__(BiLSTM(hidden, num_options, unroll=num_points), (num_points, obs_size), lr)
        self.N, self.k = num_points, max(1, episode_length // num_points)

    def features(self, s0, s_f, memory):
        return memory[..., 1:, :] - memory[..., :-1, :]

    def init_memory(self, s0):
        return jnp.broadcast_to(s0, (self.N + 1,) + s0.shape)

    def update_memory(self, memory, next_obs, t):
        """After step t: point j (the state at step j·k) is s_t for every j·k ≥ t (final at j·k = t)."""
        due = jnp.arange(self.N + 1) * self.k >= t
        return jnp.where(due[:, None], next_obs, memory)

    def points_from_rollout(self, obs, valid):
        """obs [.., T, obs] of s_1..s_T, valid [.., T] → memory [.., N+1, obs] (as in training).

        s_0 is not recorded by the evaluation rollout: obs[0] = s_1 stands in for it."""
        last = jnp.maximum(jnp.sum(valid, -1) - 1, 0)  # index of the last live state
        idx = jnp.minimum(jnp.arange(1, self.N + 1) * self.k - 1, last[..., None])
        pts = jnp.take_along_axis(obs, idx[..., None], -2)
        return jnp.concatenate([obs[..., :1, :], pts], -2)


def next_k(k, mean_log_q, k_max, threshold=0.86):
    """VALOR's curriculum: K ← min(int(1.5 K + 1), K_max) if E[log P_D] ≥ log(threshold)."""
    grown = jnp.minimum(jnp.floor(1.5 * k + 1).astype(jnp.int32), k_max)
    return jnp.where(mean_log_q >= jnp.log(threshold), grown, k).astype(jnp.int32)
