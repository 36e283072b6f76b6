"""METRA (Park, Rybkin, Levine, ICLR 2024) and LSD (Park et al., ICLR 2022) as two switches of one
objective: a state representation φ: S → R^D and the reward r = (φ(s') − φ(s))ᵀ z, paid for how
far a skill moves along its direction z in φ-space (docs/REFERENCES.md §1, "METRA, LSD and DADS").

- `constraint="dual"` (METRA): φ is kept 1-Lipschitz in the temporal distance by the constraint
  ‖φ(s') − φ(s)‖² ≤ 1, enforced by dual gradient descent. φ maximises
  r + λ · min(ε, 1 − ‖φ(s') − φ(s)‖²) with ε = 1e-3 (the slack) and λ = exp(log λ) held fixed
  in φ's gradient; log λ minimises log λ · mean(min(ε, 1 − ‖Δφ‖²)) with φ held fixed, so λ grows
  while the constraint is violated (the penalty is negative) and shrinks while it holds (the
  penalty is ε > 0). λ starts at 30.
- `constraint="spectral"` (LSD): the same reward, φ 1-Lipschitz in the Euclidean state metric
  by spectral normalisation of every layer's kernel, W / σ(W), σ estimated by power iteration
  from a left-singular vector carried in the state (one iteration per update, as torch's
  `spectral_norm`; 20 at init so the first estimates are converged). φ maximises r alone.

Skills (`skills`): discrete, D = --num-skills, Ω an integer and z its centred one-hot
(`skill_vectors.centred_one_hot`), the policy seeing obs ⊕ one-hot(Ω) as DIAYN's does; or
continuous, D = --skill-dim, z ~ N(0, I) scaled to unit length, drawn at every reset and held for
the episode, the policy seeing obs ⊕ z. A continuous run is evaluated on --num-skills fixed unit
vectors (`eval_skills`: for D = 2 the 8 compass directions first, the rest drawn from a fixed
key). The reward is recomputed at sample time from the raw transition (s, s', z) with the
current φ, as DIAYN's is.
φ is a ReLU MLP on the full observation (METRA's code: 2 × 1024; here --disc-hidden), trained
with Adam at --disc-lr on the SAC batch; log λ has its own Adam at the same rate.

The policy's SAC, as METRA's code trains it on state-based Ant and HalfCheetah (the defaults of
--algo metra and --algo lsd, `presets.ALGO_DEFAULTS`): α tuned to the target entropy −|A|/2
(--auto-alpha, --target-entropy-per-dim -0.5; SAC's own target is −|A|). That protocol's other
settings are flags with the presets' values as defaults, so that METRA, LSD and DIAYN compare at
one SAC size: lr 1e-4 (--lr, --disc-lr), batch 256 (--batch-size; the demo preset's), 200-step
episodes (--episode-length), and observations normalised by fixed per-env statistics
(--obs-norm-episodes 10000: their 10000 random 50-step rollouts, envs/obs_norm.py; or given
constants, --obs-mean / --obs-std).

Metrics: phi_loss, metra_reward (E[r] on the batch), phi_dist_sq (E‖Δφ‖²), dual_penalty
(E[min(ε, 1 − ‖Δφ‖²)]), dual_lambda (λ before the step); LSD: phi_sigma_max (the largest σ
estimate of φ's raw kernels). `eval_accuracy` scores a skill by whether its displacement in
φ-space over the rollout, φ(s_T) − φ(s_1), points closest to its own z (argmax over the D skills).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxskills.objectives.base import Objective, Transition
from jaxskills.objectives.skill_vectors import (  # noqa: F401 (fixed_skill_set: the eval set, also from here)
    EitherSkills, centred_one_hot, fixed_skill_set, mlp_apply, mlp_init, unit_normal)


@dataclass(frozen=True)
class MetraSpec:
    num_options: int  # discrete: the skills; continuous: the skills evaluated (`eval_skills`)
    constraint: str = "dual"  # dual (METRA) | spectral (LSD)
    skills: str = "discrete"  # discrete | continuous
    skill_dim: int = 0  # continuous: D (discrete: D = num_options)
    # the METRA paper's and code's values (docs/REFERENCES.md §1, "METRA, LSD and DADS")
    hidden: Sequence[int] = (1024, 1024)  # the trajectory encoder φ
    lr: float = 1e-4  # their protocol's SAC learning rate, here for φ and log λ
    eps: float = 1e-3  # the slack ε
    dual_lam: float = 30.0  # the initial λ
    power_iters: int = 1  # LSD: power iterations per update
    init_power_iters: int = 20


@struct.dataclass
class MetraState:
    phi: list  # φ's layers [{"w", "b"}]
    opt: optax.OptState
    log_lam: jax.Array  # [] (METRA; kept, unused, for LSD)
    lam_opt: optax.OptState
    sn_u: Any  # LSD: per layer the left-singular vector estimate [out]; () for METRA


# --- pure functions ----------------------------------------------------------------------
def metra_reward(phi_s, phi_next, z_vec):
    """r = (φ(s') − φ(s))ᵀ z per row."""
    return jnp.sum((phi_next - phi_s) * z_vec, -1)


def dual_penalty(phi_s, phi_next, eps):
    """min(ε, 1 − ‖φ(s') − φ(s)‖²) per row: negative where the constraint is violated."""
    return jnp.minimum(eps, 1.0 - jnp.sum((phi_next - phi_s) ** 2, -1))


def phi_objective(r, penalty, lam):
    """What φ maximises (METRA): mean(r + λ · penalty), λ held fixed."""
    return jnp.mean(r + jax.lax.stop_gradient(lam) * penalty)


def dual_loss(log_lam, penalty):
    """What log λ minimises: log λ · mean(penalty), φ held fixed."""
    return log_lam * jnp.mean(jax.lax.stop_gradient(penalty))


def power_iteration(w, u, iters: int):
    """(σ, u): σ ≈ the largest singular value of w [in, out] from `iters` power iterations
    started at u [out]; u and the right vector are held fixed in σ's gradient (torch's
    `spectral_norm`), so σ = vᵀ W u is differentiable in W."""
    v = None
    for _ in range(max(iters, 1)):
        v = w @ u
        v = v / (jnp.linalg.norm(v) + 1e-12)
        u = w.T @ v
        u = u / (jnp.linalg.norm(u) + 1e-12)
    u, v = jax.lax.stop_gradient(u), jax.lax.stop_gradient(v)
    return v @ w @ u, u


def spectral_scales(layers, us, iters: int):
    """Per layer σ estimates (the divisors of the kernels) and the new singular vectors."""
    out = [power_iteration(l["w"], u, iters) for l, u in zip(layers, us)]
    return [s for s, _ in out], tuple(u for _, u in out)


class MetraObjective(EitherSkills, Objective):
    def __init__(self, spec: MetraSpec, obs_size: int):
        if spec.constraint not in ("dual", "spectral"):
            raise ValueError(f"constraint: 'dual' (METRA) or 'spectral' (LSD), got {spec.constraint!r}")
        self.spec, self.obs_size, self.num_options = spec, obs_size, spec.num_options
        self.continuous = spec.skills == "continuous"
        self.skill_dim = spec.skill_dim if self.continuous else spec.num_options
        self.spectral = spec.constraint == "spectral"
        self.sizes = (obs_size,) + tuple(spec.hidden) + (self.skill_dim,)
        self.opt = optax.adam(spec.lr)
        self.lam_opt = optax.adam(spec.lr)

    # --- state ---------------------------------------------------------------------------
    def init(self, key):
        k_phi, k_u = jax.random.split(key)
        phi = mlp_init(k_phi, self.sizes)
        sn_u = ()
        if self.spectral:
            ks = jax.random.split(k_u, len(phi))
            u0 = [jax.random.normal(k, (l["w"].shape[1],)) for k, l in zip(ks, phi)]
            sn_u = spectral_scales(phi, [u / jnp.linalg.norm(u) for u in u0], self.spec.init_power_iters)[1]
        log_lam = jnp.log(jnp.asarray(self.spec.dual_lam, jnp.float32))
        return MetraState(phi, self.opt.init(phi), log_lam, self.lam_opt.init(log_lam), sn_u)

    # --- φ -------------------------------------------------------------------------------
    def _scales(self, phi, sn_u):
        if not self.spectral:
            return None, sn_u
        return spectral_scales(phi, sn_u, self.spec.power_iters)

    def phi(self, state, obs):
        """φ(obs) with the state's networks (LSD: kernels divided by their σ estimates)."""
        return mlp_apply(state.phi, obs, self._scales(state.phi, state.sn_u)[0])

    def normalised_kernels(self, state):
        """The kernels φ applies (LSD: W / σ̂, else W), for checking their spectral norms."""
        sc = self._scales(state.phi, state.sn_u)[0]
        if sc is None:
            return [l["w"] for l in state.phi]
        return [l["w"] / s for l, s in zip(state.phi, sc)]

    def skill_vectors(self, z):
        """z as METRA's reward reads it: the centred one-hot of an integer Ω, or z itself."""
        return z if self.continuous else centred_one_hot(z, self.skill_dim)

    # --- learning --------------------------------------------------------------------------
    def reward(self, state, batch: Transition, key=None):
        both = self.phi(state, jnp.stack([batch.obs, batch.next_obs]))
        return metra_reward(both[0], both[1], self.skill_vectors(batch.z))

    def _loss(self, phi, sn_u, log_lam, batch):
        sc, new_u = self._scales(phi, sn_u)
        both = mlp_apply(phi, jnp.stack([batch.obs, batch.next_obs]), sc)
        r = metra_reward(both[0], both[1], self.skill_vectors(batch.z))
        dist = jnp.sum((both[1] - both[0]) ** 2, -1)
        pen = dual_penalty(both[0], both[1], self.spec.eps)
        obj = phi_objective(r, pen, jnp.exp(log_lam)) if not self.spectral else jnp.mean(r)
        m = {"metra_reward": jnp.mean(r), "phi_dist_sq": jnp.mean(dist)}
        if not self.spectral:
            m["dual_penalty"] = jnp.mean(pen)
        return -obj, (m, new_u, pen, jax.lax.stop_gradient(r), sc)

    def update(self, state, batch, key):
        return self._update(state, batch)[:2]

    def _update(self, state, batch):
        (loss, (m, new_u, pen, r, sc)), g = jax.value_and_grad(self._loss, has_aux=True)(
            state.phi, state.sn_u, state.log_lam, batch)
        upd, opt = self.opt.update(g, state.opt, state.phi)
        phi = optax.apply_updates(state.phi, upd)
        log_lam, lam_opt = state.log_lam, state.lam_opt
        m = {**m, "phi_loss": loss}
        if self.spectral:
            m["phi_sigma_max"] = jnp.max(jnp.stack(sc))
        else:
            gl = jax.grad(dual_loss)(state.log_lam, pen)
            u, lam_opt = self.lam_opt.update(gl, state.lam_opt, state.log_lam)
            log_lam = optax.apply_updates(state.log_lam, u)
            m["dual_lambda"] = jnp.exp(state.log_lam)
        new = state.replace(phi=phi, opt=opt, log_lam=log_lam, lam_opt=lam_opt,
                            sn_u=new_u if self.spectral else state.sn_u)
        return new, m, r

    def reward_and_update(self, state, batch, key):
        """r with φ before the step, from the step's own forward pass (the same numbers as
        `reward`: LSD's σ̂ are computed from the same stored vectors)."""
        new, m, r = self._update(state, batch)
        return r, new, m

    # --- evaluation ------------------------------------------------------------------------
    def eval_accuracy(self, state, obs, z, valid):
        """1 where the skill's φ-displacement φ(s_last) − φ(s_1) over its valid states has the
        largest inner product with its own z among the skills' vectors (obs [n, T, obs]; the
        D skills if discrete, the K evaluated if continuous: z [n, D] is `eval_skills`' K vectors
        repeated per episode, so row i's own is vector i mod K)."""
        last = jnp.maximum(jnp.sum(valid, 1) - 1, 0)
        s_f = jnp.take_along_axis(obs, last[:, None, None], 1)[:, 0]
        d = self.phi(state, s_f) - self.phi(state, obs[:, 0])
        if not self.continuous:
            all_z = self.skill_vectors(jnp.arange(self.skill_dim))
            return (jnp.argmax(d @ all_z.T, -1) == z).astype(jnp.float32)
        K = min(self.num_options, z.shape[0])
        return (jnp.argmax(d @ z[:K].T, -1) == jnp.arange(z.shape[0]) % K).astype(jnp.float32)


def from_config(cfg, obs_size: int, constraint: str) -> MetraObjective:
    spec = MetraSpec(num_options=cfg.num_skills, constraint=constraint, skills=cfg.skills,
                     skill_dim=cfg.skill_dim or 2, hidden=tuple(cfg.disc_hidden),
                     lr=cfg.disc_lr, eps=cfg.dual_slack, dual_lam=cfg.dual_lam)
    return MetraObjective(spec, obs_size)
