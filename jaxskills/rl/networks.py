"""Small flax MLPs: tanh-Gaussian policy, twin Q, classifier heads."""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # as in haarnoja/sac


def dot_with_bias(x, w, b):
    """x w + b as one matmul, [1, x] [b; w] (x [..., in], w [..., in, out], b [..., out]; leading
    axes of w and b are ensemble members, matched by x's first axis). Meant for a GPU, where XLA
    emits the bias add as a kernel of its own after each gemm, on the update's critical path: if XLA
    fuses these concatenations into the gemm's operands, the bias comes out of the gemm itself (not
    measured yet: docs/PERFORMANCE.md §5). Same numbers up to rounding (on a GPU the bias then joins
    the matmul's TF32 inputs)."""
    ones = jnp.ones(x.shape[:-1] + (1,), x.dtype)
    xw = jnp.concatenate([ones, x], -1)
    wb = jnp.concatenate([b[..., None, :], w], -2)
    if w.ndim == 2:
        return xw @ wb
    return jnp.einsum("mbi,mio->mbo", xw, wb)


def dense_params(module: nn.Module, n_in: int, features: int):
    """A compact module's kernel [n_in, features] and bias as flax's `nn.Dense` makes them (same
    names and initialisers: LeCun-normal kernel, zero bias)."""
    return (module.param("kernel", nn.initializers.lecun_normal(), (n_in, features)),
            module.param("bias", nn.initializers.zeros_init(), (features,)))


class BiasDense(nn.Module):
    """flax's `nn.Dense` (same parameters, names and initialisers: LeCun-normal kernel, zero bias)
    computed by `dot_with_bias`."""

    features: int

    @nn.compact
    def __call__(self, x):
        return dot_with_bias(x, *dense_params(self, x.shape[-1], self.features))


class HalvesDense(nn.Module):
    """flax's `nn.Dense` (same parameters, names and initialisers) returning its output's two
    halves as two matmuls on the kernel's column halves: the gradient into x is then the sum of two
    gemms, not a gemm of the halves' gradients concatenated (on a GPU, a kernel of its own on the
    actor's critical path; docs/PERFORMANCE.md §5)."""

    features: int

    @nn.compact
    def __call__(self, x):
        k, b = dense_params(self, x.shape[-1], self.features)
        n = self.features // 2
        return x @ k[:, :n] + b[:n], x @ k[:, n:] + b[n:]


class MLP(nn.Module):
    """ReLU MLP. bias_in_dot: each layer's bias inside its matmul (`dot_with_bias`), same
    parameters (the trainer's A/B knob for the GPU, `Trainer.set_bias_in_dot`). halves: the output
    layer returns its two halves (`HalvesDense`, which adds its bias; the policy's mean and log-std),
    same parameters."""

    hidden: Sequence[int]
    out: int
    bias_in_dot: bool = False
    halves: bool = False

    @nn.compact
    def __call__(self, x):
        dense = BiasDense if self.bias_in_dot else nn.Dense
        for i, h in enumerate(self.hidden):
            x = nn.relu(dense(h, name=f"Dense_{i}")(x))
        if self.halves:
            return HalvesDense(self.out, name=f"Dense_{len(self.hidden)}")(x)
        return dense(self.out, name=f"Dense_{len(self.hidden)}")(x)


class Policy(nn.Module):
    """Outputs the mean and log-std of a Gaussian squashed by tanh."""

    hidden: Sequence[int]
    action_size: int
    bias_in_dot: bool = False
    split_head: bool = False  # mean and log-std as two matmuls (`HalvesDense`), same parameters

    @nn.compact
    def __call__(self, x):
        if self.split_head:
            mean, log_std = MLP(self.hidden, 2 * self.action_size, self.bias_in_dot, halves=True)(x)
        else:
            mean, log_std = jnp.split(MLP(self.hidden, 2 * self.action_size, self.bias_in_dot)(x), 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class EnsembleMLP:
    """M independent MLPs with stacked parameters ({"w": [M, in, out], "b": [M, out]} a layer),
    evaluated as one batched matmul per layer: on a GPU, one kernel for all M members instead
    of M. Initialised like flax's `nn.Dense` (LeCun-normal kernels, zero biases)."""

    def __init__(self, hidden: Sequence[int], out: int, members: int):
        self.sizes, self.members = tuple(hidden) + (out,), members
        self.bias_in_dot = False  # each layer's bias inside its batched matmul (`dot_with_bias`)

    def init(self, key, in_size: int):
        layers, n_in = [], in_size
        for n_out in self.sizes:
            key, k = jax.random.split(key)
            ks = jax.random.split(k, self.members)
            w = jax.vmap(lambda kk: nn.initializers.lecun_normal()(kk, (n_in, n_out)))(ks)
            layers.append({"w": w, "b": jnp.zeros((self.members, n_out))})
            n_in = n_out
        return layers

    def apply(self, params, x, first: int = 0):
        """x [M, B, in] (member m on its own rows) → [M, B, out]. first > 0: x is layer first − 1's
        output before its ReLU (a ReLU comes before every layer but the first)."""
        for i, layer in enumerate(params[first:], first):
            if i > 0:
                x = nn.relu(x)
            if self.bias_in_dot:
                x = dot_with_bias(x, layer["w"], layer["b"])
            else:
                x = jnp.einsum("mbi,mio->mbo", x, layer["w"]) + layer["b"][:, None]
        return x

    def apply_split(self, params, parts):
        """`apply` to every member of the one input concatenate(parts, -1) (parts [B, in_k]) without
        concatenating: the first layer as Σ_k part_k W[rows of part k] + b. Meant for a GPU, where
        the concatenation is a kernel of its own on the update's critical path (docs/PERFORMANCE.md
        §5: the critic's [s, a] in batch 14's program); a part that does not depend on the path
        (s: the batch) has its product computed beside it. Same numbers up to rounding; the first
        layer adds its bias (`bias_in_dot` applies from the second layer on)."""
        w, b, off, h = params[0]["w"], params[0]["b"], 0, 0.0
        for x in parts:
            h = h + jnp.einsum("bi,mio->mbo", x, w[:, off:off + x.shape[-1]])
            off += x.shape[-1]
        return self.apply(params, h + b[:, None], first=1)


class TwinQ:
    """Two critics Q_1, Q_2(s, a) as one 2-member `EnsembleMLP` (params stacked on axis 0)."""

    def __init__(self, hidden: Sequence[int]):
        self.net = EnsembleMLP(hidden, 1, 2)
        self.split_input = False  # the first layer as s W_s + a W_a + b (`EnsembleMLP.apply_split`)

    def init(self, key, obs, act):
        return self.net.init(key, obs.shape[-1] + act.shape[-1])

    def apply(self, params, obs, act):
        if self.split_input:
            q = self.net.apply_split(params, [obs, act])[..., 0]
        else:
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
