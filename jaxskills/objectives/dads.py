"""DADS (Sharma, Gu, Levine, Kumar, Hausman: "Dynamics-Aware Unsupervised Discovery of Skills",
ICLR 2020): skills paid for predictable, distinguishable dynamics (docs/REFERENCES.md §1, "METRA,
LSD and DADS").

A skill-dynamics model q(Δ | s, z), Δ = s' − s, Gaussian with a fixed std (1) around a learned
mean μ(s, z); the model's inputs are normalised (s by running mean and variance, batch
normalisation's running statistics without a learned affine, momentum 0.1, updated from each
training batch). The target Δ is normalised by the same kind of running statistics, so that the
fixed std is on the scale of the env's steps (this project's choice; the issue's facts name the
inputs only). The reward is DADS's estimate of I(s'; z | s): q(Δ|s) is approximated by the mean
of q(Δ|s, z_i) over L alternatives z_i drawn from the skill prior p(z), and

    r = log(L + 1) − log(1 + Σ_i exp(log q(Δ|s, z_i) − log q(Δ|s, z)))

0 where q ignores the skill, up to log(L + 1) where Δ is impossible under every alternative.
L = 100 (`--dads-alternatives`). The reward is recomputed at sample time from the raw transition
with the current model; its alternatives are drawn from the key the trainer hands
`reward_and_update`.

Skills (`skills`):
- discrete: z one-hot of D = --num-skills, the prior uniform; the model is evaluated once for each
  of the D skills and the L alternatives gather from those D values (the same numbers as
  evaluating each alternative);
- continuous: z a unit vector of D = --skill-dim, drawn from this project's continuous prior
  (N(0, I) scaled to unit length, METRA's; `skill_vectors`) at every reset and held for the
  episode, the policy seeing obs ⊕ z. The L alternatives of each row are drawn from that same
  prior, as DADS's estimate draws them from p(z), and the model is evaluated on each (L forward
  passes a row). A continuous run is evaluated on --num-skills fixed unit vectors (for D = 2 the
  8 compass directions first).

Metrics: dyn_loss (−E log q(Δn|s, z) of the normalised Δ, before the step), dads_reward (E[r]).
`eval_accuracy`: 1 where Σ_t log q(Δ_t|s_t, z_j) over a skill's rollout is largest at its own
z_j, among the D skills (discrete) or the evaluated vectors (continuous).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxskills.objectives.base import Objective, Transition
from jaxskills.objectives.skill_vectors import EitherSkills, mlp_apply, mlp_init, unit_normal


@dataclass(frozen=True)
class DadsSpec:
    num_options: int
    hidden: Sequence[int] = (1024, 1024)  # as METRA's code's networks
    lr: float = 1e-4  # METRA's protocol's learning rate
    std: float = 1.0  # the model's fixed standard deviation (normalised Δ)
    alternatives: int = 100  # L (docs/REFERENCES.md §1, "METRA, LSD and DADS")
    momentum: float = 0.1  # running statistics (torch BatchNorm's default)
    skills: str = "discrete"  # discrete | continuous
    skill_dim: int = 0  # continuous: D (discrete: D = num_options)


@struct.dataclass
class RunningNorm:
    mean: jax.Array
    var: jax.Array

    def __call__(self, x):
        return (x - self.mean) / jnp.sqrt(self.var + 1e-5)

    def updated(self, x, momentum):
        """Batch normalisation's running statistics after the batch x [B, n] (unbiased var)."""
        b = x.shape[0]
        var = jnp.var(x, 0) * b / max(b - 1, 1)
        return RunningNorm((1 - momentum) * self.mean + momentum * jnp.mean(x, 0),
                           (1 - momentum) * self.var + momentum * var)


@struct.dataclass
class DadsState:
    params: list
    opt: optax.OptState
    s_norm: RunningNorm
    d_norm: RunningNorm


# --- pure functions ----------------------------------------------------------------------
def gaussian_log_q(delta, mu, std):
    """log N(delta; mu, std² I), summed over the last axis."""
    n = delta.shape[-1]
    return -0.5 * jnp.sum(((delta - mu) / std) ** 2, -1) - n * np.log(std * np.sqrt(2 * np.pi))


def dads_reward(log_q_z, log_q_alt):
    """log(L + 1) − log(1 + Σ_i exp(log_q_alt_i − log_q_z)); log_q_z [...], log_q_alt [..., L]."""
    L = log_q_alt.shape[-1]
    diff = log_q_alt - log_q_z[..., None]
    lse = jax.nn.logsumexp(jnp.concatenate([jnp.zeros_like(diff[..., :1]), diff], -1), -1)
    return np.log(L + 1.0) - lse


class DadsObjective(EitherSkills, Objective):
    def __init__(self, spec: DadsSpec, obs_size: int):
        self.spec, self.obs_size, self.num_options = spec, obs_size, spec.num_options
        self.continuous = spec.skills == "continuous"
        self.skill_dim = spec.skill_dim if self.continuous else spec.num_options
        self.sizes = (obs_size + self.skill_dim,) + tuple(spec.hidden) + (obs_size,)
        self.opt = optax.adam(spec.lr)

    def init(self, key):
        p = mlp_init(key, self.sizes)
        n = self.obs_size
        unit = lambda: RunningNorm(jnp.zeros(n), jnp.ones(n))
        return DadsState(p, self.opt.init(p), unit(), unit())

    # --- the skill-dynamics model ------------------------------------------------------------
    def skill_vectors(self, z, dtype=jnp.float32):
        """What the model reads of z: the one-hot of an integer skill, or the vector itself."""
        return z.astype(dtype) if self.continuous else jax.nn.one_hot(z, self.num_options, dtype=dtype)

    def log_q_of(self, params, s_norm, d_norm, obs, next_obs, zs):
        """log q(Δ|s, z_j) for each of the skill vectors zs [..., J, D] of each row: [..., J]."""
        J = zs.shape[-2]
        s = jnp.broadcast_to(s_norm(obs)[..., None, :], obs.shape[:-1] + (J, self.obs_size))
        zs = jnp.broadcast_to(zs.astype(obs.dtype), obs.shape[:-1] + zs.shape[-2:])
        mu = mlp_apply(params, jnp.concatenate([s, zs], -1))
        return gaussian_log_q(d_norm(next_obs - obs)[..., None, :], mu, self.spec.std)

    def log_q_all(self, params, s_norm, d_norm, obs, next_obs):
        """log q(Δ|s, j) for every discrete skill j: [..., D]."""
        return self.log_q_of(params, s_norm, d_norm, obs, next_obs, jnp.eye(self.num_options, dtype=obs.dtype))

    def log_q(self, params, s_norm, d_norm, obs, next_obs, z):
        x = jnp.concatenate([s_norm(obs), self.skill_vectors(z, obs.dtype)], -1)
        return gaussian_log_q(d_norm(next_obs - obs), mlp_apply(params, x), self.spec.std)

    def alternatives(self, key, z):
        """The L alternative skills of each row, drawn from the prior: [..., L] integer skills
        (discrete, uniform) or [..., L, D] unit vectors (continuous)."""
        L = self.spec.alternatives
        if self.continuous:
            return unit_normal(key, z.shape[:-1] + (L, self.skill_dim))
        return jax.random.randint(key, z.shape + (L,), 0, self.num_options)

    # --- learning ----------------------------------------------------------------------------
    def reward(self, state, batch: Transition, key=None):
        """r on each row, its L alternatives drawn uniformly from `key` (a fixed key if None)."""
        key = jax.random.PRNGKey(0) if key is None else key
        alt = self.alternatives(key, batch.z)
        if self.continuous:
            p, sn, dn = state.params, state.s_norm, state.d_norm
            own = self.log_q(p, sn, dn, batch.obs, batch.next_obs, batch.z)
            return dads_reward(own, self.log_q_of(p, sn, dn, batch.obs, batch.next_obs, alt))
        lq = self.log_q_all(state.params, state.s_norm, state.d_norm, batch.obs, batch.next_obs)
        own = jnp.take_along_axis(lq, batch.z[..., None], -1)[..., 0]
        return dads_reward(own, jnp.take_along_axis(lq, alt, -1))

    def _loss(self, params, s_norm, d_norm, b):
        lq = self.log_q(params, s_norm, d_norm, b.obs, b.next_obs, b.z)
        return -jnp.mean(lq)

    def update(self, state, batch, key):
        m = self.spec.momentum
        s_norm = state.s_norm.updated(batch.obs, m)
        d_norm = state.d_norm.updated(batch.next_obs - batch.obs, m)
        loss, g = jax.value_and_grad(self._loss)(state.params, s_norm, d_norm, batch)
        upd, opt = self.opt.update(g, state.opt, state.params)
        new = DadsState(optax.apply_updates(state.params, upd), opt, s_norm, d_norm)
        return new, {"dyn_loss": loss}

    def reward_and_update(self, state, batch, key):
        k_r, k_u = jax.random.split(key)
        r = self.reward(state, batch, k_r)
        new, m = self.update(state, batch, k_u)
        return r, new, {**m, "dads_reward": jnp.mean(r)}

    # --- evaluation ----------------------------------------------------------------------------
    def eval_accuracy(self, state, obs, z, valid):
        """obs [n, T, obs], valid [n, T]; z [n] skills (discrete: scored among the D skills) or
        [n, D] vectors (continuous: among the K evaluated ones; z is `eval_skills`' K vectors
        repeated per episode, so row i's own is vector i mod K)."""
        s, s1 = obs[:, :-1], obs[:, 1:]
        if self.continuous:
            K = min(self.num_options, z.shape[0])
            lq = self.log_q_of(state.params, state.s_norm, state.d_norm, s, s1, z[:K])  # [n, T-1, K]
            own = jnp.arange(z.shape[0]) % K
        else:
            lq = self.log_q_all(state.params, state.s_norm, state.d_norm, s, s1)  # [K, T-1, D]
            own = z
        w = valid[:, 1:].astype(lq.dtype)[..., None]
        return (jnp.argmax(jnp.sum(lq * w, 1), -1) == own).astype(jnp.float32)


def from_config(cfg, obs_size: int) -> DadsObjective:
    spec = DadsSpec(num_options=cfg.num_skills, hidden=tuple(cfg.disc_hidden), lr=cfg.disc_lr,
                    alternatives=cfg.dads_alternatives, skills=cfg.skills, skill_dim=cfg.skill_dim or 2)
    return DadsObjective(spec, obs_size)
