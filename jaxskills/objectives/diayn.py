"""DIAYN (Eysenbach et al. 2018): fixed uniform prior, one skill per episode, a discriminator
q(z|s) on every state, reward r = log q(z|s_{t+1}) − log p(z) (seed paper eq. 3).

Differences from the original code (haarnoja/sac `diayn.py`, REFERENCES §1), on purpose:
- the reward uses the true next state s_{t+1} (the original used s_t);
- z is resampled at every reset, also after early termination (the original sampled once per
  1000-step epoch, so an early-terminated episode kept its z and one stored transition spanned a reset).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxskills.objectives.base import Objective, Transition
from jaxskills.rl.networks import MLP


@struct.dataclass
class ClassifierState:
    params: dict
    opt: optax.OptState


@dataclass(frozen=True)
class DIAYNConfig:
    num_skills: int = 50
    hidden: Sequence[int] = (300, 300)
    lr: float = 3e-4
    add_log_p: bool = True  # False: r = log q(z|s) only (the original MountainCar setting)


class StateDiscriminator:
    """q(Ω|s): an MLP on the full observation (no actions), trained by cross-entropy."""

    def __init__(self, obs_size, num_options, hidden, lr):
        self.net = MLP(tuple(hidden), num_options)
        self.opt = optax.adam(lr)
        self.obs_size = obs_size

    def init(self, key) -> ClassifierState:
        p = self.net.init(key, jnp.zeros((1, self.obs_size)))
        return ClassifierState(p, self.opt.init(p))

    def log_probs(self, params, obs):
        return jax.nn.log_softmax(self.net.apply(params, obs), -1)

    def loss(self, params, obs, z, weight=None):
        lp = self.log_probs(params, obs)
        nll = -jnp.take_along_axis(lp, z[..., None], -1)[..., 0]
        acc = (jnp.argmax(lp, -1) == z).astype(jnp.float32)
        w = jnp.ones_like(nll) if weight is None else weight
        n = jnp.maximum(jnp.sum(w), 1.0)
        return jnp.sum(w * nll) / n, {"disc_loss": jnp.sum(w * nll) / n, "disc_acc": jnp.sum(w * acc) / n}

    def step(self, st: ClassifierState, obs, z, weight=None):
        (_, m), g = jax.value_and_grad(self.loss, has_aux=True)(st.params, obs, z, weight)
        upd, opt = self.opt.update(g, st.opt, st.params)
        return ClassifierState(optax.apply_updates(st.params, upd), opt), m


class DIAYN(Objective):
    def __init__(self, cfg: DIAYNConfig, obs_size: int):
        if cfg.num_skills < 2:
            raise ValueError(f"--num-skills must be >= 2, got {cfg.num_skills}")
        self.cfg = cfg
        self.num_options = cfg.num_skills
        self.obs_size = obs_size
        self.disc = StateDiscriminator(obs_size, cfg.num_skills, cfg.hidden, cfg.lr)

    def init(self, key):
        return self.disc.init(key)

    def reward(self, state: ClassifierState, batch: Transition):
        """r = log q(z|s_{t+1}) − log p(z), with p uniform: log p(z) = −log K."""
        lp = self.disc.log_probs(state.params, batch.next_obs)
        log_q = jnp.take_along_axis(lp, batch.z[..., None], -1)[..., 0]
        log_p = -jnp.log(float(self.num_options))
        return log_q - log_p if self.cfg.add_log_p else log_q

    def update(self, state, batch: Transition, key):
        return self.disc.step(state, batch.next_obs, batch.z)

    def eval_accuracy(self, state, obs, z, valid):
        pred = jnp.argmax(self.disc.log_probs(state.params, obs), -1)  # [K, T]
        hit = (pred == z[:, None]) & valid
        return jnp.sum(hit, 1) / jnp.maximum(jnp.sum(valid, 1), 1)
