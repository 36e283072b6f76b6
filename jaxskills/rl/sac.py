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

from jaxskills.rl.networks import Policy, TwinQ, tanh_gaussian_sample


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

    def __init__(self, cfg: SACConfig, obs_size: int, action_size: int):
        self.cfg = cfg
        self.obs_size, self.action_size = obs_size, action_size
        self.policy_net = Policy(tuple(cfg.hidden), action_size)
        self.q_net = TwinQ(tuple(cfg.hidden))
        chain = [optax.clip_by_global_norm(cfg.grad_clip)] if cfg.grad_clip else []
        self.opt = optax.chain(*chain, optax.adam(cfg.lr))
        self.alpha_opt = optax.adam(cfg.lr)
        self.target_entropy = (
            -float(action_size) if cfg.target_entropy is None else float(cfg.target_entropy))

    def init(self, key) -> SACState:
        k1, k2 = jax.random.split(key)
        o = jnp.zeros((1, self.obs_size))
        a = jnp.zeros((1, self.action_size))
        pp = self.policy_net.init(k1, o)
        qp = self.q_net.init(k2, o, a)
        la = jnp.log(jnp.asarray(self.cfg.alpha, jnp.float32))
        return SACState(pp, qp, qp, la, self.opt.init(pp), self.opt.init(qp), self.alpha_opt.init(la))

    # --- acting -------------------------------------------------------------------------
    def act(self, policy_params, obs, key, deterministic=False):
        mean, log_std = self.policy_net.apply(policy_params, obs)
        if deterministic:
            return jnp.tanh(mean)
        return tanh_gaussian_sample(key, mean, log_std)[0]

    def _sample(self, policy_params, obs, key):
        mean, log_std = self.policy_net.apply(policy_params, obs)
        return tanh_gaussian_sample(key, mean, log_std)

    # --- losses (pure) ------------------------------------------------------------------
    def critic_loss(self, q_params, st: SACState, b: Batch, key):
        alpha = jnp.exp(st.log_alpha)
        a2, logp2 = self._sample(st.policy, b.next_obs, key)
        tq1, tq2 = self.q_net.apply(st.q_target, b.next_obs, a2)
        v2 = jnp.minimum(tq1, tq2) - alpha * logp2
        target = jax.lax.stop_gradient(b.reward + self.cfg.gamma * b.mask * v2)
        q1, q2 = self.q_net.apply(q_params, b.obs, b.action)
        loss = 0.5 * (jnp.mean((q1 - target) ** 2) + jnp.mean((q2 - target) ** 2))
        return loss, {"q_loss": loss, "q_mean": jnp.mean(q1)}

    def actor_loss(self, policy_params, st: SACState, b: Batch, key):
        alpha = jnp.exp(st.log_alpha)
        a, logp = self._sample(policy_params, b.obs, key)
        q1, q2 = self.q_net.apply(st.q, b.obs, a)
        loss = jnp.mean(alpha * logp - jnp.minimum(q1, q2))
        return loss, {"pi_loss": loss, "entropy": -jnp.mean(logp), "logp": jnp.mean(logp)}

    def alpha_loss(self, log_alpha, mean_logp):
        return -log_alpha * jax.lax.stop_gradient(mean_logp + self.target_entropy)

    # --- one gradient step on every SAC part ------------------------------------------
    def update(self, st: SACState, b: Batch, key):
        k1, k2 = jax.random.split(key)
        (_, qm), g = jax.value_and_grad(self.critic_loss, has_aux=True)(st.q, st, b, k1)
        upd, q_opt = self.opt.update(g, st.q_opt, st.q)
        q = optax.apply_updates(st.q, upd)
        st = st.replace(q=q, q_opt=q_opt)

        (_, pm), g = jax.value_and_grad(self.actor_loss, has_aux=True)(st.policy, st, b, k2)
        upd, p_opt = self.opt.update(g, st.policy_opt, st.policy)
        st = st.replace(policy=optax.apply_updates(st.policy, upd), policy_opt=p_opt)

        if self.cfg.auto_alpha:
            g = jax.grad(self.alpha_loss)(st.log_alpha, pm["logp"])
            upd, a_opt = self.alpha_opt.update(g, st.alpha_opt, st.log_alpha)
            st = st.replace(log_alpha=optax.apply_updates(st.log_alpha, upd), alpha_opt=a_opt)

        tau = self.cfg.tau
        st = st.replace(q_target=jax.tree.map(lambda t, s: (1 - tau) * t + tau * s, st.q_target, st.q))
        metrics = {**qm, **pm, "alpha": jnp.exp(st.log_alpha)}
        metrics.pop("logp")
        return st, metrics
