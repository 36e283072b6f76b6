"""A categorical classifier over options, q(Ω|x), trained by (weighted) cross-entropy.

The three discriminator kinds (seed paper §II–III) differ only in what x is, `features(s0, s_f,
memory)`: the state s_f (DIAYN eq. 3), the pair (s0, s_f) (VIC, Algorithm 1), or the sampled
trajectory (VALOR). They share the loss, the optimiser step and the accuracy metric here.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxskills.rl.networks import FlatLayout


@struct.dataclass
class ClassifierState:
    params: dict
    opt: optax.OptState


class Classifier:
    """Static part: a flax `net` mapping inputs of shape `in_shape` to K logits, and its optimiser."""

    def __init__(self, net, in_shape, lr):
        self.net, self.in_shape, self.opt = net, tuple(in_shape), optax.adam(lr)
        self.flat = False  # `init` stores the parameters as one vector (one Adam kernel)
        self._layout = None

    def features(self, s0, s_f, memory):
        raise NotImplementedError

    def init_memory(self, s0):
        return ()

    def update_memory(self, memory, next_obs, t):
        return memory

    def init(self, key) -> ClassifierState:
        p = self.net.init(key, jnp.zeros((1,) + self.in_shape))
        if self.flat:
            self._layout = FlatLayout(p)
            p = self._layout.ravel(p)
        return ClassifierState(p, self.opt.init(p))

    def tree(self, params):
        """The parameter PyTree (unravelled if stored flat)."""
        if not hasattr(params, "shape"):
            return params
        if self._layout is None:
            self._layout = FlatLayout(jax.eval_shape(self.net.init, jax.random.PRNGKey(0),
                                                     jnp.zeros((1,) + self.in_shape)))
        return self._layout.unravel(params)

    def log_probs(self, params, x):
        return jax.nn.log_softmax(self.net.apply(self.tree(params), x), -1)

    def log_q(self, params, x, z):
        return _pick(self.log_probs(params, x), z)

    def log_q_and_hit(self, params, x, z):
        """Per row: log q(z|x), and 1 where z is the classifier's first choice (else 0)."""
        lp = self.log_probs(params, x)
        return _pick(lp, z), (jnp.argmax(lp, -1) == z).astype(lp.dtype)

    def loss(self, params, x, z, weight=None):
        loss, (m, _) = self._loss_log_q(params, x, z, weight)
        return loss, m

    def _loss_log_q(self, params, x, z, weight=None):
        return self.loss_from_logits(self.net.apply(self.tree(params), x), z, weight)

    @staticmethod
    def loss_from_logits(logits, z, weight=None):
        """Cross-entropy −Σ w log q(z|x) / Σ w from the logits; ((loss, metrics), log q(z|x))."""
        lp = jax.nn.log_softmax(logits, -1)
        log_q = _pick(lp, z)
        acc = (jnp.argmax(lp, -1) == z).astype(jnp.float32)
        w = jnp.ones_like(log_q) if weight is None else weight
        n = jnp.maximum(jnp.sum(w), 1.0)
        loss = -jnp.sum(w * log_q) / n
        return loss, ({"disc_loss": loss, "disc_acc": jnp.sum(w * acc) / n}, log_q)

    def step(self, st: ClassifierState, x, z, weight=None):
        return self.step_with_log_q(st, x, z, weight)[:2]

    def step_with_log_q(self, st: ClassifierState, x, z, weight=None):
        """One Adam step on the cross-entropy; also log q(z|x) under the params before the step
        (from the same forward pass)."""
        (_, (m, log_q)), g = jax.value_and_grad(self._loss_log_q, has_aux=True)(st.params, x, z, weight)
        return self.apply_grad(st, g), m, jax.lax.stop_gradient(log_q)

    def held_with_log_q(self, st: ClassifierState, x, z, weight=None):
        """`step_with_log_q`'s outputs without the step (its other branch under a gate): (st,
        metrics, log q), from the forward pass alone."""
        _, (m, log_q) = self._loss_log_q(st.params, x, z, weight)
        return st, m, log_q

    def apply_grad(self, st: ClassifierState, g) -> ClassifierState:
        """One Adam step along the loss gradient g."""
        upd, opt = self.opt.update(g, st.opt, st.params)
        return ClassifierState(optax.apply_updates(st.params, upd), opt)


def _pick(log_probs, z):
    """log_probs[..., z] as a one-hot dot (its gradient is elementwise: no scatter kernel)."""
    return jnp.sum(log_probs * jax.nn.one_hot(z, log_probs.shape[-1], dtype=log_probs.dtype), -1)
