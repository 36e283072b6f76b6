"""Small flax MLPs: tanh-Gaussian policy, twin Q, classifier heads."""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # as in haarnoja/sac


class MLP(nn.Module):
    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.relu(nn.Dense(h)(x))
        return nn.Dense(self.out)(x)


class Policy(nn.Module):
    """Outputs the mean and log-std of a Gaussian squashed by tanh."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, x):
        h = MLP(self.hidden, 2 * self.action_size)(x)
        mean, log_std = jnp.split(h, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class TwinQ(nn.Module):
    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, act):
        x = jnp.concatenate([obs, act], -1)
        q1 = MLP(self.hidden, 1)(x)[..., 0]
        q2 = MLP(self.hidden, 1)(x)[..., 0]
        return q1, q2


def tanh_gaussian_sample(key, mean, log_std):
    """Reparameterised sample a = tanh(u), u ~ N(mean, std); returns (a, log pi(a))."""
    std = jnp.exp(log_std)
    u = mean + std * jax.random.normal(key, mean.shape)
    logp = jnp.sum(-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)
    # log |d tanh(u)/du| = 2 (log 2 - u - softplus(-2u)), numerically stable
    logp -= jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), -1)
    return jnp.tanh(u), logp
