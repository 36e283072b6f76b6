"""Skill vectors shared by the metric-aware objectives (METRA, LSD, DADS), and the small ReLU MLP
their networks are made of, as pure functions (docs/REFERENCES.md §1, "METRA, LSD and DADS").

Discrete skills are integer ids Ω ∈ {0..D−1}, as for DIAYN; METRA and LSD read them as the
one-hot centred to zero mean, (onehot − 1/D) · D / (D − 1), so that the D skill vectors sum to 0
and the hot entry is 1 (METRA's code for discrete skills).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import linen as nn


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
