"""Skill controller: a meta-policy that picks one of K frozen skills every k steps (`--switch-every`)
to maximise the env's own reward, hosted by the fused trainer as an objective.

- The skill index is the option Ω. `option_ends` after exactly k steps (and the env's reset starts
  a new one), and the trainer draws the next Ω from `prior_logits`: the meta-policy, ε-greedy in
  Q(s0, ·) (`--meta-epsilon`); evaluation is greedy.
- The low-level policy is the skill run's SAC policy, loaded into the state and frozen
  (`trains_policy = False`: the trainer skips SAC's update); it sees exactly the input it was
  trained with (`inputs`, e.g. VIC's time left in the option).
- Learning is SMDP Q-learning (Sutton, Precup & Singh 1999) on the segments: `observe` sums the
  discounted env reward of each env's current segment, and keeps every finished one (s0, Ω,
  R = Σ γ^i r_i, s_f, length, terminated) in a ring buffer of `--end-buffer-size` segments;
  `update` is a Double-DQN step on `--batch-size` of them, target R + γ^len (1 − terminated)
  Q_target(s_f, argmax Q(s_f, ·)), Polyak-averaged target (`--tau`). A segment cut by the time
  limit bootstraps (the time limit is not in the state). The Q network uses the learned prior's
  settings: `--disc-hidden` widths (as VIC's p^C), `--prior-lr`.

Why Q-learning rather than REINFORCE on a categorical p(Ω|s): it is off-policy (every stored
segment is reused, no importance weights needed for old segments), it bootstraps across segments
(the worth of a k-step choice depends on the choices after it, which a per-segment REINFORCE
ignores or must wait a whole episode for), and ε-greedy does not depend on the reward's scale
(a softmax over returns would need a temperature tuned per env).

Over a continuous skill space (the skills of a `--skills continuous` run: `VectorController`) the
meta-policy's action is the skill vector itself, a D-dim continuous action, so it is learned by
SAC (Haarnoja et al. 2018; `rl/sac.py`) on the same segments: the actor is a tanh-Gaussian
π(a|s0) on (−1, 1)^D, and the skill fed to the frozen policy, obs ⊕ z, held for the k steps, is
z = a / ‖a‖. Normalised rather than a tanh-squashed a fed as it is: the skill policy trained only
on unit vectors (z ~ N(0, I) at unit length), so a shorter z is an input it never saw (and
METRA's reward (φ(s') − φ(s))ᵀ z pays a skill in proportion to ‖z‖: the length carries no
behaviour of its own), while every direction of the sphere is reachable from (−1, 1)^D. The
critic Q(s0, a) learns the SMDP target R + γ^len (1 − terminated)(min Q̄(s_f, a') − α log π(a'|s_f))
(SAC's one-step target with γ · mask = γ^len); the temperature is tuned to SAC's target entropy
−D (auto-α from --alpha: a segment return's scale varies with the env and k, which a fixed α
would have to be tuned to). --meta-epsilon is the probability that a new skill is drawn from the
skills' prior instead of from π while training; evaluation takes π's mean, z = tanh(μ)/‖tanh(μ)‖.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxskills.envs.rollout import eval_states
from jaxskills.envs.rollout import rollout as env_rollout
from jaxskills.objectives.base import Objective, Transition
from jaxskills.objectives.extrinsic import skill_inputs
from jaxskills.objectives.presets import end_buffer_rows
from jaxskills.objectives.skill_vectors import ContinuousSkills, unit
from jaxskills.rl import replay
from jaxskills.rl.networks import MLP
from jaxskills.rl.sac import SAC, Batch, SACConfig


@struct.dataclass
class Segment:
    s0: jax.Array
    z: jax.Array
    ret: jax.Array  # Σ_i γ^i r_i over the segment
    s_f: jax.Array
    length: jax.Array
    terminated: jax.Array


@struct.dataclass
class ControllerState:
    q: dict
    q_target: dict
    opt: optax.OptState
    acc: jax.Array  # [num_envs] discounted env return of each env's current segment
    segs: replay.ReplayState  # finished segments


class Controller(Objective):
    trains_policy = False

    def __init__(self, num_options, obs_size, num_envs, switch_every, inputs: Objective, hidden=(300, 300),
                 lr=3e-4, gamma=0.99, tau=0.01, epsilon=0.1, batch_size=128, segment_buffer=10_000):
        self.num_options, self.obs_size, self.num_envs = num_options, obs_size, num_envs
        self.k, self.inputs, self.gamma, self.tau, self.epsilon = switch_every, inputs, gamma, tau, epsilon
        self.batch_size, self.segment_buffer = batch_size, segment_buffer
        self.end_rows = segment_buffer
        self.extra_action_size = inputs.extra_action_size
        self.net, self.opt = MLP(tuple(hidden), num_options), optax.adam(lr)

    def init(self, key):
        o = jnp.zeros(self.obs_size)
        q = self.net.init(key, o[None])
        row = Segment(o, jnp.zeros((), jnp.int32), jnp.zeros(()), o, jnp.zeros((), jnp.int32), jnp.zeros((), bool))
        return ControllerState(q, q, self.opt.init(q), jnp.zeros(self.num_envs),
                               replay.init(row, self.segment_buffer))

    # --- the meta-policy over skills ----------------------------------------------------------
    def q_values(self, state, s):
        return self.net.apply(state.q, s)

    def prior_logits(self, state, s0):
        """log of ε-greedy in Q(s0, ·): (1 − ε) on the greedy skill, ε/K on each."""
        greedy = jax.nn.one_hot(jnp.argmax(self.q_values(state, s0), -1), self.num_options)
        return jnp.log((1 - self.epsilon) * greedy + self.epsilon / self.num_options)

    def option_ends(self, state, opt, next_obs, action=None):
        return opt.t >= self.k

    def policy_input(self, obs, z, t):
        return self.inputs.policy_input(obs, z, t)

    @property
    def policy_input_size(self):
        return self.inputs.policy_input_size

    # --- learning -----------------------------------------------------------------------------
    def reward(self, state, batch):  # the SAC batch's reward (unused: SAC is frozen)
        return batch.reward_env

    def observe(self, state, tr: Transition):
        acc = state.acc + self.gamma ** (tr.t - 1).astype(jnp.float32) * tr.reward_env
        end = tr.option_end | tr.terminated | tr.truncated
        rows = Segment(tr.s0, tr.z, acc, tr.next_obs, tr.t, tr.terminated)
        return state.replace(acc=jnp.where(end, 0.0, acc), segs=replay.insert_masked(state.segs, rows, end))

    def update(self, state, batch, key):
        seg = replay.sample(state.segs, key, self.batch_size)
        w = (state.segs.size > 0).astype(jnp.float32)
        a2 = jnp.argmax(self.net.apply(state.q, seg.s_f), -1)
        v2 = jnp.take_along_axis(self.net.apply(state.q_target, seg.s_f), a2[:, None], -1)[:, 0]
        disc = self.gamma ** seg.length.astype(jnp.float32) * (1.0 - seg.terminated.astype(jnp.float32))
        y = jax.lax.stop_gradient(seg.ret + disc * v2)

        def loss(p):
            qz = jnp.take_along_axis(self.net.apply(p, seg.s0), seg.z[:, None], -1)[:, 0]
            return w * jnp.mean((qz - y) ** 2), qz

        (l, qz), g = jax.value_and_grad(loss, has_aux=True)(state.q)
        upd, opt = self.opt.update(g, state.opt, state.q)
        q = optax.apply_updates(state.q, upd)
        qt = jax.tree.map(lambda t, s: (1 - self.tau) * t + self.tau * s, state.q_target, q)
        m = {"meta_q_loss": l, "meta_q_mean": jnp.mean(qz), "segment_return": jnp.mean(seg.ret),
             "segments": state.segs.size.astype(jnp.float32)}
        return state.replace(q=q, q_target=qt, opt=opt), m

    def eval_accuracy(self, state, obs, z, valid):
        return jnp.full(z.shape[:1], jnp.nan)

    # --- evaluation (`rollout`) ------------------------------------------------------------------
    def greedy_skill(self, state, obs):
        """The skill the greedy meta-policy picks at obs [n, obs]: argmax Q."""
        return jnp.argmax(self.q_values(state, obs), -1).astype(jnp.int32)

    def random_skill(self, key, obs):
        """A uniformly random skill per row (the baseline of `rollout`)."""
        return jax.random.randint(key, obs.shape[:1], 0, self.num_options)

    def skill_template(self, n):
        return jnp.zeros(n, jnp.int32)


@struct.dataclass
class VectorControllerState:
    meta: Any  # the meta-policy's SACState (actor π(a|s0), twin critic Q(s0, a), targets, α)
    acc: jax.Array  # [num_envs] discounted env return of each env's current segment
    segs: replay.ReplayState  # finished segments, z the meta action a


class VectorController(Controller):
    """The controller over a continuous skill space: SAC on the segments, the skill z = a/‖a‖ of
    the meta action a (module docstring). OptionState.z holds a; `policy_input` normalises it."""

    def __init__(self, num_options, obs_size, num_envs, switch_every, inputs: ContinuousSkills, hidden=(300, 300),
                 lr=3e-4, gamma=0.99, tau=0.01, epsilon=0.1, batch_size=128, segment_buffer=10_000, alpha=0.1):
        super().__init__(num_options, obs_size, num_envs, switch_every, inputs, hidden, lr, gamma, tau, epsilon,
                         batch_size, segment_buffer)
        self.skill_dim = inputs.skill_dim
        self.meta = SAC(SACConfig(hidden=tuple(hidden), lr=lr, gamma=gamma, tau=tau, alpha=alpha, auto_alpha=True),
                        obs_size, self.skill_dim)

    def init(self, key):
        o = jnp.zeros(self.obs_size)
        row = Segment(o, jnp.zeros(self.skill_dim), jnp.zeros(()), o, jnp.zeros((), jnp.int32),
                      jnp.zeros((), bool))
        return VectorControllerState(self.meta.init(key), jnp.zeros(self.num_envs),
                                     replay.init(row, self.segment_buffer))

    # --- the meta-policy over skill vectors ---------------------------------------------------------
    def prior_logits(self, state, s0):
        raise TypeError("a controller over skill vectors has no discrete prior: sample_option draws z")

    def sample_option(self, state, key, s0):
        """a ~ π(·|s0), or with probability ε a skill from the prior (a unit vector)."""
        k_pi, k_prior, k_eps = jax.random.split(key, 3)
        a = self.meta.act(state.meta.policy, s0, k_pi)
        prior = self.inputs.sample_option((), k_prior, s0)
        take = jax.random.uniform(k_eps, s0.shape[:-1] + (1,)) < self.epsilon
        return jnp.where(take, prior, a)

    def policy_input(self, obs, z, t):
        return self.inputs.policy_input(obs, unit(z), t)

    def eval_skills(self, episodes: int):
        return self.inputs.eval_skills(episodes)

    def update(self, state, batch, key):
        seg = replay.sample(state.segs, key, self.batch_size)
        k = jax.random.fold_in(key, 1)
        # SAC's target r + γ m V(s'): m = γ^(len−1)(1 − terminated) makes it the SMDP's γ^len
        mask = self.gamma ** (seg.length.astype(jnp.float32) - 1.0) * (1.0 - seg.terminated.astype(jnp.float32))
        meta, m = self.meta.update(state.meta, Batch(seg.s0, seg.z, seg.ret, mask, seg.s_f), k)
        have = state.segs.size > 0  # no segment has finished yet: nothing to learn from
        meta = jax.tree.map(lambda new, old: jnp.where(have, new, old), meta, state.meta)
        m = {"meta_q_loss": jnp.where(have, m["q_loss"], 0.0), "meta_q_mean": m["q_mean"],
             "meta_pi_loss": m["pi_loss"], "meta_entropy": m["entropy"], "meta_alpha": m["alpha"],
             "segment_return": jnp.mean(seg.ret), "segments": state.segs.size.astype(jnp.float32)}
        return state.replace(meta=meta), m

    def greedy_skill(self, state, obs):
        """z = tanh(μ)/‖tanh(μ)‖ of π's mean at obs [n, obs]: [n, D] (a unit vector)."""
        return unit(self.meta.act(state.meta.policy, obs, None, deterministic=True))

    def random_skill(self, key, obs):
        """A skill vector per row from the skills' prior."""
        return self.inputs.sample_option((), key, obs)

    def skill_template(self, n):
        return jnp.zeros((n, self.skill_dim))


def from_config(cfg, obs_size):
    inputs = skill_inputs(cfg, obs_size)
    args = (cfg.num_skills, obs_size, cfg.num_envs, cfg.switch_every, inputs, tuple(cfg.disc_hidden), cfg.prior_lr,
            cfg.gamma, cfg.tau, cfg.meta_epsilon, cfg.batch_size, end_buffer_rows(cfg))
    if isinstance(inputs, ContinuousSkills):
        return VectorController(*args, alpha=cfg.alpha)
    return Controller(*args)


def rollout(trainer, ts, key, episodes: int, mode: str = "greedy"):
    """Deterministic skills, one episode each of `episodes` envs (from `envs.rollout.eval_states(env,
    key, episodes)`); the skill re-chosen every k steps by the greedy meta-policy (`greedy`) or
    at random (`uniform`, the baseline: a uniformly random skill, or a skill vector from the prior).
    Returns return [E], z [E, T] (the skill followed at each step; [E, T, D] skill vectors over a
    continuous skill space), valid [E, T]."""
    obj = trainer.objective

    def act(s, carry, k):
        z, t = carry
        k_z, _ = jax.random.split(k)
        pick = obj.greedy_skill(ts.obj, s.obs) if mode == "greedy" else obj.random_skill(k_z, s.obs)
        new = (t % obj.k == 0).reshape((1,) * z.ndim)
        z = jnp.where(new, pick.astype(z.dtype), z)
        a = trainer.sac.act(ts.sac.policy, obj.policy_input(s.obs, z, t % obj.k), None, deterministic=True)
        return a[..., :trainer.act_size], (z, t + 1), {"z": z}

    keys = jax.random.split(jax.random.split(key)[1], trainer.venv.episode_length)
    carry = (obj.skill_template(episodes), jnp.zeros((), jnp.int32))
    rec, _ = env_rollout(trainer.venv.env, eval_states(trainer.venv.env, key, episodes), act, lambda s: {}, keys,
                         carry=carry)
    return jnp.sum(rec["reward"] * rec["valid"], 1), rec["z"], rec["valid"]
