"""Small flax MLPs: tanh-Gaussian policy, twin Q, classifier heads."""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # as in haarnoja/sac


class MLP(nn.Module):
    """ReLU MLP (flax `nn.Dense` layers named Dense_0, Dense_1, ...)."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for i, h in enumerate(self.hidden):
            x = nn.relu(nn.Dense(h, name=f"Dense_{i}")(x))
        return nn.Dense(self.out, name=f"Dense_{len(self.hidden)}")(x)


class Policy(nn.Module):
    """Outputs the mean and log-std of a Gaussian squashed by tanh."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, x):
        mean, log_std = jnp.split(MLP(self.hidden, 2 * self.action_size)(x), 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class EnsembleMLP:
    """M independent MLPs with stacked parameters ({"w": [M, in, out], "b": [M, out]} a layer),
    evaluated as one batched matmul per layer: on a GPU, one kernel for all M members instead
    of M. Initialised like flax's `nn.Dense` (LeCun-normal kernels, zero biases)."""

    def __init__(self, hidden: Sequence[int], out: int, members: int):
        self.sizes, self.members = tuple(hidden) + (out,), members

    def init(self, key, in_size: int):
        layers, n_in = [], in_size
        for n_out in self.sizes:
            key, k = jax.random.split(key)
            ks = jax.random.split(k, self.members)
            w = jax.vmap(lambda kk: nn.initializers.lecun_normal()(kk, (n_in, n_out)))(ks)
            layers.append({"w": w, "b": jnp.zeros((self.members, n_out))})
            n_in = n_out
        return layers

    def apply(self, params, x):
        """x [M, B, in] (member m on its own rows) → [M, B, out]."""
        for i, layer in enumerate(params):
            if i > 0:
                x = nn.relu(x)
            x = jnp.einsum("mbi,mio->mbo", x, layer["w"]) + layer["b"][:, None]
        return x


class TwinQ:
    """Two critics Q_1, Q_2(s, a) as one 2-member `EnsembleMLP` (params stacked on axis 0)."""

    def __init__(self, hidden: Sequence[int]):
        self.net = EnsembleMLP(hidden, 1, 2)

    def init(self, key, obs, act):
        return self.net.init(key, obs.shape[-1] + act.shape[-1])

    def apply(self, params, obs, act):
        x = jnp.concatenate([obs, act], -1)
        q = self.net.apply(params, jnp.broadcast_to(x, (2,) + x.shape))[..., 0]
        return q[0], q[1]


def tanh_gaussian_sample(key, mean, log_std):
    """Reparameterised sample a = tanh(u), u ~ N(mean, std); returns (a, log pi(a))."""
    return tanh_gaussian(jax.random.normal(key, mean.shape), mean, log_std)


def tanh_gaussian(noise, mean, log_std):
    """a = tanh(mean + std * noise) and its log-density log pi(a)."""
    std = jnp.exp(log_std)
    u = mean + std * noise
    logp = jnp.sum(-0.5 * noise ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)
    # log |d tanh(u)/du| = 2 (log 2 - u - softplus(-2u)), numerically stable
    logp -= jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), -1)
    return jnp.tanh(u), logp


class FlatLayout:
    """A PyTree of float32 arrays kept as one vector (static offsets): `ravel` / `unravel`.

    With the parameters stored flat, Adam and the Polyak average are one elementwise kernel per
    network instead of one per leaf (on a GPU a small update is bound by its number of kernels);
    the matmuls read their weights as slices of the vector."""

    def __init__(self, template):
        leaves, self.treedef = jax.tree.flatten(template)
        self.shapes = [tuple(x.shape) for x in leaves]
        sizes = [int(np.prod(s)) for s in self.shapes]
        self.offsets = [0] + list(np.cumsum(sizes))
        self.size = self.offsets[-1]
        self.unravel = _unravel_fn(self)  # vec [..., size] (leading axes kept) → the PyTree

    def ravel(self, tree):
        return jnp.concatenate([jnp.ravel(x) for x in jax.tree.leaves(tree)])

    def _slices(self, vec):
        lead = vec.shape[:-1]
        parts = [vec[..., a:b].reshape(lead + s) for a, b, s in zip(self.offsets, self.offsets[1:], self.shapes)]
        return jax.tree.unflatten(self.treedef, parts)


def _unravel_fn(layout: FlatLayout):
    """vec [..., size] (leading axes kept) → the PyTree, by slices; its gradient is one
    concatenation of the leaves' cotangents (autodiff's own transpose of a slice is a pad, which
    would sum one full-size pad per leaf)."""

    @jax.custom_vjp
    def unravel(vec):
        return layout._slices(vec)

    def fwd(vec):
        return layout._slices(vec), None

    def bwd(_, cts):
        leaves = jax.tree.leaves(cts)
        lead = leaves[0].shape[:leaves[0].ndim - len(layout.shapes[0])]
        return (jnp.concatenate([c.reshape(lead + (-1,)) for c in leaves], -1),)

    unravel.defvjp(fwd, bwd)
    return unravel
