"""Skill vectors shared by the metric-aware objectives (METRA, LSD, DADS), and the small ReLU MLP
their networks are made of, as pure functions (docs/REFERENCES.md §1, "METRA, LSD and DADS").

Discrete skills are integer ids Ω ∈ {0..D−1}, as for DIAYN; METRA and LSD read them as the
one-hot centred to zero mean, (onehot − 1/D) · D / (D − 1), so that the D skill vectors sum to 0
and the hot entry is 1 (METRA's code for discrete skills).

Continuous skills are unit vectors z ∈ R^D, z ~ N(0, I) scaled to unit length (METRA's prior for
continuous skills), drawn at every reset and held for the episode; the policy sees obs ⊕ z. A
continuous run is evaluated on a fixed set of unit vectors (`fixed_skill_set`). `ContinuousSkills`
is that skill space as an objective's inputs: what the objectives that read a continuous run's
skills without training them (finetuning, the controller) feed its frozen policy.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import linen as nn

from jaxskills.objectives.base import Objective


def centred_one_hot(z: jax.Array, d: int, dtype=jnp.float32) -> jax.Array:
    """(one-hot(z) − 1/D) · D / (D − 1): [..., D]."""
    return (jax.nn.one_hot(z, d, dtype=dtype) - 1.0 / d) * (d / (d - 1.0))


def mlp_init(key, sizes) -> list:
    """Layers {"w": [in, out], "b": [out]} for sizes (in, h1, ..., out), LeCun-normal kernels and
    zero biases as flax's `nn.Dense`."""
    layers = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:]):
        key, k = jax.random.split(key)
        layers.append({"w": nn.initializers.lecun_normal()(k, (n_in, n_out)), "b": jnp.zeros(n_out)})
    return layers


def mlp_apply(layers, x, scales=None):
    """ReLU MLP; `scales` (one per layer) divides each kernel (spectral normalisation)."""
    for i, l in enumerate(layers):
        w = l["w"] if scales is None else l["w"] / scales[i]
        x = x @ w + l["b"]
        if i < len(layers) - 1:
            x = jax.nn.relu(x)
    return x


# --- continuous skills ---------------------------------------------------------------------------
def unit_normal(key, shape):
    """z ~ N(0, I) scaled to unit length along the last axis."""
    z = jax.random.normal(key, shape)
    return z / jnp.maximum(jnp.linalg.norm(z, axis=-1, keepdims=True), 1e-12)


def unit(z):
    """z scaled to unit length along the last axis (a zero vector stays zero)."""
    return z / jnp.maximum(jnp.linalg.norm(z, axis=-1, keepdims=True), 1e-12)


def fixed_skill_set(n: int, d: int):
    """n unit skill vectors [n, d] to evaluate a continuous skill space on: for d = 2 the 8
    compass directions (E, NE, N, ...) first, the rest (all of them for d != 2) drawn from the
    fixed key PRNGKey(0)."""
    fixed = jnp.zeros((0, d))
    if d == 2:
        a = jnp.arange(8) * (jnp.pi / 4)
        fixed = jnp.stack([jnp.cos(a), jnp.sin(a)], -1)[:n]
    rest = unit_normal(jax.random.PRNGKey(0), (n - fixed.shape[0], d))
    return jnp.concatenate([fixed, rest], 0)


class ContinuousSkills(Objective):
    """A continuous skill space as inputs: D-dim unit vectors from the prior, the policy input
    obs ⊕ z, and `num_options` fixed vectors to evaluate (`fixed_skill_set`). Trains nothing; an
    objective that holds a continuous run's skills (`extrinsic.skill_inputs`) feeds them through it."""

    def __init__(self, num_options: int, obs_size: int, skill_dim: int):
        self.num_options, self.obs_size, self.skill_dim = num_options, obs_size, skill_dim

    def init(self, key):
        return ()

    def sample_option(self, state, key, s0):
        return unit_normal(key, s0.shape[:-1] + (self.skill_dim,))

    def policy_input(self, obs, z, t):
        return jnp.concatenate([obs, z.astype(obs.dtype)], -1)

    @property
    def policy_input_size(self):
        return self.obs_size + self.skill_dim

    def eval_skills(self, episodes: int):
        return jnp.tile(fixed_skill_set(self.num_options, self.skill_dim), (episodes, 1))


class EitherSkills:
    """For an objective whose skills are discrete (the base class's) or, where `self.continuous`,
    D-dim unit vectors (`self.skill_dim`) as `ContinuousSkills` has them; put before the base
    class (METRA, LSD and DADS)."""

    def sample_option(self, state, key, s0):
        if not self.continuous:
            return super().sample_option(state, key, s0)
        return unit_normal(key, s0.shape[:-1] + (self.skill_dim,))

    def policy_input(self, obs, z, t):
        if not self.continuous:
            return super().policy_input(obs, z, t)
        return jnp.concatenate([obs, z.astype(obs.dtype)], -1)

    @property
    def policy_input_size(self):
        return self.obs_size + self.skill_dim

    def eval_skills(self, episodes: int):
        if not self.continuous:
            return super().eval_skills(episodes)
        return jnp.tile(fixed_skill_set(self.num_options, self.skill_dim), (episodes, 1))
