"""Functional Soft Actor-Critic (Haarnoja et al. 2018): tanh-Gaussian policy, twin Q with
Polyak-averaged targets, fixed or auto-tuned temperature. Pure losses, optax optimisers.

The learner knows nothing about skills: callers pass inputs that already contain obs ⊕ one-hot(Ω),
the (intrinsic) reward and the bootstrap mask (0 at termination / option end, 1 at truncation).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxskills.rl.networks import FlatLayout, Policy, TwinQ, tanh_gaussian, tanh_gaussian_sample


@dataclass(frozen=True)
class SACConfig:
    hidden: Sequence[int] = (300, 300)
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.01
    alpha: float = 0.1  # initial (or fixed) temperature
    auto_alpha: bool = False
    target_entropy: float | None = None  # default -action_size
    grad_clip: float | None = None


@struct.dataclass
class SACState:
    policy: dict
    q: dict
    q_target: dict
    log_alpha: jax.Array
    policy_opt: optax.OptState
    q_opt: optax.OptState
    alpha_opt: optax.OptState


@struct.dataclass
class Batch:
    obs: jax.Array  # [B, in] obs ⊕ option encoding
    action: jax.Array  # [B, act]
    reward: jax.Array  # [B]
    mask: jax.Array  # [B] 1 to bootstrap from next_obs, 0 at termination
    next_obs: jax.Array  # [B, in]


class SAC:
    """Static description (networks, optimisers); all state lives in `SACState`."""

    def __init__(self, cfg: SACConfig, obs_size: int, action_size: int, flat: bool = False):
        self.cfg = cfg
        # flat: `init` stores each network's parameters as one vector (`FlatLayout`), so Adam and
        # the Polyak average are one kernel per network; every method reads either layout.
        self.flat = flat
        self.obs_size, self.action_size = obs_size, action_size
        self.policy_net = Policy(tuple(cfg.hidden), action_size)
        self.q_net = TwinQ(tuple(cfg.hidden))
        chain = [optax.clip_by_global_norm(cfg.grad_clip)] if cfg.grad_clip else []
        self.opt = optax.chain(*chain, optax.adam(cfg.lr))
        self.alpha_opt = optax.adam(cfg.lr)
        self.target_entropy = (
            -float(action_size) if cfg.target_entropy is None else float(cfg.target_entropy))
        o, a = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
        k0 = jax.random.PRNGKey(0)
        self._pi_layout = FlatLayout(jax.eval_shape(self.policy_net.init, k0, o))
        self._q_layout = FlatLayout(jax.eval_shape(self.q_net.init, k0, o, a))

    def pi(self, p):
        """The policy's parameter PyTree (unravelled if stored flat)."""
        return self._pi_layout.unravel(p) if hasattr(p, "shape") else p

    def qp(self, p):
        """The twin critic's parameter PyTree (unravelled if stored flat)."""
        return self._q_layout.unravel(p) if hasattr(p, "shape") else p

    def in_layout(self, st: SACState) -> SACState:
        """st's policy, critic and target in this SAC's layout (flat or per-leaf), from either
        (e.g. skills trained with another --flat-params)."""
        def conv(p, layout):
            if self.flat:
                return p if hasattr(p, "shape") else layout.ravel(p)
            return layout.unravel(p) if hasattr(p, "shape") else p

        return st.replace(policy=conv(st.policy, self._pi_layout), q=conv(st.q, self._q_layout),
                          q_target=conv(st.q_target, self._q_layout))

    def init(self, key) -> SACState:
        k1, k2 = jax.random.split(key)
        o = jnp.zeros((1, self.obs_size))
        a = jnp.zeros((1, self.action_size))
        pp = self.policy_net.init(k1, o)
        qp = self.q_net.init(k2, o, a)
        if self.flat:
            pp, qp = self._pi_layout.ravel(pp), self._q_layout.ravel(qp)
        la = jnp.log(jnp.asarray(self.cfg.alpha, jnp.float32))
        return SACState(pp, qp, qp, la, self.opt.init(pp), self.opt.init(qp), self.alpha_opt.init(la))

    # --- acting -------------------------------------------------------------------------
    def act(self, policy_params, obs, key, deterministic=False):
        mean, log_std = self.policy_net.apply(self.pi(policy_params), obs)
        if deterministic:
            return jnp.tanh(mean)
        return tanh_gaussian_sample(key, mean, log_std)[0]

    # --- losses (pure): the definitions; `update` steps on each -------------------------------
    def critic_loss(self, q_params, st: SACState, b: Batch, noise2):
        """½ Σ_i E (Q_i(s,a) − y)², y = r + γ m (min_j Q̄_j(s',a') − α log π(a'|s')), a' ~ π(·|s')
        (noise2: its standard-normal draw [B, act])."""
        alpha = jnp.exp(st.log_alpha)
        a2, logp2 = tanh_gaussian(noise2, *self.policy_net.apply(self.pi(st.policy), b.next_obs))
        tq1, tq2 = self.q_net.apply(self.qp(st.q_target), b.next_obs, a2)
        v2 = jnp.minimum(tq1, tq2) - alpha * logp2
        target = jax.lax.stop_gradient(b.reward + self.cfg.gamma * b.mask * v2)
        q1, q2 = self.q_net.apply(self.qp(q_params), b.obs, b.action)
        loss = 0.5 * (jnp.mean((q1 - target) ** 2) + jnp.mean((q2 - target) ** 2))
        return loss, {"q_loss": loss, "q_mean": jnp.mean(q1)}

    def actor_loss(self, policy_params, st: SACState, b: Batch, noise):
        """E[α log π(a|s) − min_j Q_j(s,a)], a ~ π(·|s) reparameterised (noise [B, act])."""
        alpha = jnp.exp(st.log_alpha)
        a, logp = tanh_gaussian(noise, *self.policy_net.apply(self.pi(policy_params), b.obs))
        q1, q2 = self.q_net.apply(self.qp(st.q), b.obs, a)
        loss = jnp.mean(alpha * logp - jnp.minimum(q1, q2))
        return loss, {"pi_loss": loss, "entropy": -jnp.mean(logp), "logp": jnp.mean(logp)}

    def alpha_loss(self, log_alpha, mean_logp):
        return -log_alpha * jax.lax.stop_gradient(mean_logp + self.target_entropy)

    def grads(self, st: SACState, b: Batch, noise):
        """((loss, metrics), (policy gradient, critic gradient)) at the pre-step parameters, the
        losses taken one by one. On the CPU (FLOP-bound) and on a GPU, where the two gradients
        are independent chains of kernels that CONCURRENT command buffers run side by side, this
        is faster than one forward/backward pass over all losses: +9 % at 5 skills, +28 % at 50
        on an H100 (docs/PERFORMANCE.md; benchmarks/sac_one_pass.py holds that pass)."""
        B = b.obs.shape[0]
        (lq, qm), g_q = jax.value_and_grad(self.critic_loss, has_aux=True)(st.q, st, b, noise[B:])
        (lp, pm), g_pi = jax.value_and_grad(self.actor_loss, has_aux=True)(st.policy, st, b, noise[:B])
        return (lq + lp, {**qm, **pm}), (g_pi, g_q)

    # --- one gradient step on every SAC part ------------------------------------------
    def update(self, st: SACState, b: Batch, key, noise=None):
        """One step of the critic, the actor and (auto_alpha) the temperature, every gradient
        taken at the pre-step parameters as in haarnoja/sac (its TF graph runs the three train ops
        together) and brax's SAC; then the Polyak target update."""
        B = b.obs.shape[0]
        if noise is None:  # [for a ~ π(s); for a' ~ π(s')] (the trainer draws a whole iteration's)
            noise = jax.random.normal(key, (2 * B, self.action_size))
        (_, m), (g_pi, g_q) = self.grads(st, b, noise)
        upd, q_opt = self.opt.update(g_q, st.q_opt, st.q)
        q = optax.apply_updates(st.q, upd)
        upd, p_opt = self.opt.update(g_pi, st.policy_opt, st.policy)
        st = st.replace(q=q, q_opt=q_opt, policy=optax.apply_updates(st.policy, upd), policy_opt=p_opt)
        if self.cfg.auto_alpha:
            g = jax.grad(self.alpha_loss)(st.log_alpha, m["logp"])
            upd, a_opt = self.alpha_opt.update(g, st.alpha_opt, st.log_alpha)
            st = st.replace(log_alpha=optax.apply_updates(st.log_alpha, upd), alpha_opt=a_opt)
        tau = self.cfg.tau
        st = st.replace(q_target=jax.tree.map(lambda t, s: (1 - tau) * t + tau * s, st.q_target, st.q))
        metrics = {**m, "alpha": jnp.exp(st.log_alpha)}
        metrics.pop("logp")
        return st, metrics
