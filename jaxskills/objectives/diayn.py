"""DIAYN (Eysenbach et al. 2018): fixed uniform prior, one skill per episode, a discriminator
q(z|s) on every state, reward r = log q(z|s_{t+1}) − log p(z) (seed paper eq. 3).

DIAYN is the preset (prior=uniform, duration=episode, disc_input=state) of the one configurable
objective `jaxskills.objectives.options.OptionObjective` (`OptionSpec`'s defaults); this module
holds its discriminator.

Differences from the original code (haarnoja/sac `diayn.py`, docs/REFERENCES.md §1), on purpose:
- the reward uses the true next state s_{t+1} (the original used s_t);
- z is resampled at every reset, also after early termination (the original sampled once per
  1000-step epoch, so an early-terminated episode kept its z and one stored transition spanned a reset).
"""
from __future__ import annotations

from jaxskills.objectives.classifier import Classifier, ClassifierState  # noqa: F401 (re-export)
from jaxskills.rl.networks import MLP


class StateDiscriminator(Classifier):
    """q(Ω|s): an MLP on the full observation s = s_{t+1} (no actions, no s0)."""

    def __init__(self, obs_size, num_options, hidden, lr):
        super().__init__(MLP(tuple(hidden), num_options), (obs_size,), lr)
        self.obs_size = obs_size

    def features(self, s0, s_f, memory):
        return s_f
