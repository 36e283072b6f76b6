"""One configurable option-discovery objective: prior × duration × discriminator input.

The seed paper (§II–III, §V) sets DIAYN, VALOR and VIC apart on three axes; each is a switch here,
and the algorithms are presets of the switches (`jaxskills.objectives.presets.ALGO_AXES`):

| algo     | prior               | duration             | discriminator input         |
|----------|---------------------|----------------------|-----------------------------|
| diayn    | uniform p(Ω)        | episode              | state: q(Ω|s_{t+1}), eq. 3  |
| valor    | uniform, K curric.  | episode              | trajectory: P_D(Ω|τ)        |
| vic      | learned p^C(Ω|s0)   | fixed k (or learned) | s0_sf: q(Ω|s0,s_f), Alg. 1  |
| proposal | learned p^C(Ω|s0)   | fixed k, chained     | state: q(Ω|s_{t+1})         |

Reward r_I = log q(Ω|x) − log p(Ω|s0) (eq. 1b; eq. 3 with p uniform; −log p dropped with
--no-add-log-p). With the `state` input it is paid on every step; with `s0_sf` / `trajectory`
only on the transition that ends the option (its own rule, or env termination), 0 elsewhere.

Option ends and bootstrapping (the critic's mask is the base `bootstrap_mask`: 0 at termination
or option end, so the intra-option critic never bootstraps across an option end):
- `fixed`: the option ends after `option_length` steps; the policy and critic see the time left
  (L − t)/L. Chained: the trainer samples the next Ω from p(Ω|s_f) and sets s0 ← s_f.
- `learned`: a stop decision, kept simple: one extra action dimension of the SAC policy,
  a_stop > 0 ⇒ stop, capped at `max_option_length` (time left is shown w.r.t. the cap). SAC
  trains it on the same r_I, so stopping is worth r_I now and continuing is worth γ V(s', Ω).
- `episode`: one option per episode. With an end-paid reward (`s0_sf`, `trajectory`) the time
  limit T is the option's own end (option_end at t = T: reward paid, no bootstrap) and the policy
  sees (T − t)/T; with the `state` input (DIAYN) the time limit is a plain truncation.
- A time-limit truncation in the middle of an option (T not a multiple of k, or a learned option
  cut by T) is treated as a truncation, not an option end: no reward, the critic bootstraps from
  s_{t+1} with the option's time left (the option would have gone on), and the row is not used
  to train the discriminator or the prior (its s_f is not an option's end).

Option-end rows: an end-paid discriminator and the learned prior learn from option ends only,
about one row in k of the replay buffer (one in T for VALOR), so `observe` keeps the most recent
`end_buffer_size` of them (s0, s_f, Ω, memory; by default max(64, 2·num_envs), about each env's
last two option ends, `presets.end_buffer_rows`: VIC's Algorithm 1 and VALOR's VPG are
on-policy) in the objective state and `update` samples its batch there (`batch_size` rows). The
prior is reinforced (REINFORCE with a batch-mean baseline, `vic.reinforce_loss`) on these rows
with r_I recomputed by the current networks; the rows come from the last few priors (off-policy,
no importance weights). With the `state` input the prior's return is the option's last-step
reward log q(Ω|s_f) − log p^C(Ω|s0). By default what learns from these rows steps on every SAC
update, so each row is in many batches (≈ batch_size × its updates in the buffer / buffer rows);
`disc_passes` P > 0 steps it only once batch_size / P new option ends have arrived (VIC's
Algorithm 1 trains on each option once; metric end_steps: the share of updates that stepped).

Metrics (returned by `update`): disc_loss, disc_acc, prior_entropy (nats, E_s0 H(p(·|s0))),
effective_options = exp(prior_entropy), mi_bits = E[log q − log p] / ln 2 over the discriminator's
batch (option-end rows: an estimate of I(Ω; s_f|s0); with `state`: of I(Ω; s)), log_q_mean,
end_ready (1 once the end buffer holds a full batch), prior_loss (learned prior), valor_k.
Per logging interval (`interval_metrics`), kinds with option ends (VIC, VALOR, the proposal's
q(Ω|s_f)): fresh_log_q, fresh_acc, fresh_mi_bits, fresh_prior_acc (the prior's guess, fresh_acc's
baseline), fresh_ends, the discriminator on the interval's option ends, each scored as it ended
(before the discriminator trains on it; disc_acc and mi_bits are on the end buffer's rows it trains
on, which it can fit without generalising). The VALOR curriculum acts in `curriculum_step`, once per
logging interval, on fresh_log_q (E[log P_D(c|τ)] over the interval's episodes), and only if every
update of the interval had a full batch.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxskills.objectives.base import Objective, Transition
from jaxskills.objectives.classifier import ClassifierState
from jaxskills.objectives.diayn import StateDiscriminator
from jaxskills.objectives.presets import end_buffer_rows, resolve_axes
from jaxskills.objectives.valor import TrajectoryDecoder, next_k
from jaxskills.objectives.vic import FinalStateDiscriminator, LearnedPrior
from jaxskills.rl import replay


@dataclass(frozen=True)
class OptionSpec:
    num_options: int
    prior: str = "uniform"  # uniform | learned
    duration: str = "episode"  # episode | fixed | learned
    disc_input: str = "state"  # state | s0_sf | trajectory
    curriculum: str = "none"  # none | valor
    option_length: int = 50
    max_option_length: int = 100
    episode_length: int = 1000
    traj_points: int = 10
    hidden: Sequence[int] = (300, 300)
    disc_lr: float = 3e-4
    prior_lr: float = 3e-4
    prior_entropy_coef: float = 0.0
    add_log_p: bool = True
    lstm_hidden: int = 64
    k_init: int = 2
    k_threshold: float = 0.86
    end_buffer_size: int = 10_000
    batch_size: int = 128
    disc_passes: float = 0.0


@struct.dataclass
class EndRow:
    s0: jax.Array
    s_f: jax.Array
    z: jax.Array
    memory: Any


@struct.dataclass
class OptionObjState:
    disc: ClassifierState
    prior: Any  # ClassifierState of p^C, or () for a uniform prior
    k: jax.Array  # [] int32 active options (VALOR's K; K_max without the curriculum)
    ends: Any  # replay.ReplayState of EndRow, or () where unused
    new_ends: Any = ()  # [] float32 option ends since the last end-row step (--disc-passes), or ()


class OptionObjective(Objective):
    def __init__(self, spec: OptionSpec, obs_size: int):
        self.spec, self.obs_size, self.num_options = spec, obs_size, spec.num_options
        K, h = spec.num_options, tuple(spec.hidden)
        self.disc = {
            "state": lambda: StateDiscriminator(obs_size, K, h, spec.disc_lr),
            "s0_sf": lambda: FinalStateDiscriminator(obs_size, K, h, spec.disc_lr),
            "trajectory": lambda: TrajectoryDecoder(obs_size, K, spec.episode_length, spec.traj_points,
                                                    spec.lstm_hidden, spec.disc_lr),
        }[spec.disc_input]()
        self.prior_net = LearnedPrior(obs_size, K, h, spec.prior_lr) if spec.prior == "learned" else None
        self.at_end = spec.disc_input != "state"  # r_I only on the option's last transition
        self.uses_ends = self.at_end or self.prior_net is not None
        self.end_rows = spec.end_buffer_size if self.uses_ends else 0
        fresh = ("fresh_log_q", "fresh_acc", "fresh_mi_bits", "fresh_prior_acc")  # `interval_metrics`
        self.nan_metrics = fresh if self.uses_ends else ()  # (DIAYN: none, its program unchanged)
        self.horizon = {"fixed": spec.option_length, "learned": spec.max_option_length,
                        "episode": spec.episode_length if self.at_end else 0}[spec.duration]
        self.extra_action_size = int(spec.duration == "learned")

    # --- state ----------------------------------------------------------------------------
    def init(self, key):
        k1, k2 = jax.random.split(key)
        s = self.spec
        prior = self.prior_net.init(k2) if self.prior_net else ()
        k = jnp.asarray(s.k_init if s.curriculum == "valor" else s.num_options, jnp.int32)
        ends = ()
        if self.uses_ends:
            o = jnp.zeros(self.obs_size)
            ends = replay.init(EndRow(o, o, jnp.zeros((), jnp.int32), self.disc.init_memory(o)),
                               s.end_buffer_size)
        new_ends = jnp.zeros((), jnp.float32) if self.uses_ends and s.disc_passes > 0 else ()
        return OptionObjState(self.disc.init(k1), prior, k, ends, new_ends)

    # --- options --------------------------------------------------------------------------
    def prior_logits(self, state, s0):
        if self.prior_net:
            return self.prior_net.log_probs(state.prior.params, s0)
        k = state.k
        lp = jnp.where(jnp.arange(self.num_options) < k, -jnp.log(k.astype(jnp.float32)), -jnp.inf)
        return jnp.broadcast_to(lp, s0.shape[:-1] + (self.num_options,))

    def log_prior(self, state, s0, z):
        """log p(Ω|s0) of the option followed (uniform: −log K, without reading s0)."""
        if self.prior_net:
            return jnp.take_along_axis(self.prior_logits(state, s0), z[..., None], -1)[..., 0]
        return jnp.full(z.shape, -jnp.log(jnp.asarray(state.k, jnp.float32)))

    def option_ends(self, state, opt, next_obs, action=None):
        t, d = opt.t, self.spec.duration
        if d == "fixed":
            return t >= self.horizon
        if d == "learned":
            return (action[..., -1] > 0) | (t >= self.horizon)
        if self.at_end:  # the episode's time limit is this option's own end
            return t >= self.spec.episode_length
        return jnp.zeros(t.shape, bool)

    def init_memory(self, s0):
        return self.disc.init_memory(s0)

    def update_memory(self, memory, next_obs, t):
        return self.disc.update_memory(memory, next_obs, t)

    def policy_input(self, obs, z, t):
        """obs ⊕ one-hot(Ω) (⊕ time left in the option, (L − t mod L)/L, where L is its horizon)."""
        x = [obs, jax.nn.one_hot(z, self.num_options, dtype=obs.dtype)]
        if self.horizon:
            L = self.horizon
            x.append(((L - t % L) / L).astype(obs.dtype)[..., None])
        return jnp.concatenate(x, -1)

    @property
    def policy_input_size(self):
        return self.obs_size + self.num_options + int(bool(self.horizon))

    # --- learning ---------------------------------------------------------------------------
    def _x(self, b):
        return b.next_obs if not self.at_end else self.disc.features(b.s0, b.next_obs, b.memory)

    def _reward_rows(self, state, batch: Transition):
        r = self.disc.log_q(state.disc.params, self._x(batch), batch.z)
        if self.spec.add_log_p:
            r = r - self.log_prior(state, batch.s0 if self.prior_net else None, batch.z)
        return r

    def reward(self, state, batch: Transition):
        """r_I = log q(Ω|x) − log p(Ω|s0); end-paid kinds: only where the option ends, else 0.

        End-paid kinds evaluate the discriminator only on the batch's ending rows (about one in
        the horizon: one in T for VALOR), gathered into `_compact_rows(B)` slots; a batch with
        more ending rows than that takes the plain path over all rows. Same numbers either way."""
        if not self.at_end:
            return self._reward_rows(state, batch)
        return self._on_ends(batch, lambda b: self._reward_rows(state, b))

    def _on_ends(self, batch: Transition, f):
        """f(rows) [n, ...] on the rows of `batch` [B] where the option ends (own end or
        termination), 0 elsewhere; f sees the ending rows gathered into `_compact_rows(B)` slots,
        or, where more rows end than that, the whole batch."""
        end = batch.option_end | batch.terminated
        B = end.shape[0]
        M = self._compact_rows(B)

        def full(_):
            out = f(batch)
            return jnp.where(end.reshape(end.shape + (1,) * (out.ndim - end.ndim)), out, 0.0)

        if M >= B or end.ndim != 1:  # (rows stacked over time: the plain path)
            return full(None)

        def compact(_):
            idx = jnp.nonzero(end, size=M, fill_value=B)[0]  # B: an empty slot
            sub = jax.tree.map(lambda x: x[jnp.minimum(idx, B - 1)], batch)
            out = f(sub)
            return jnp.zeros((B,) + out.shape[1:], jnp.float32).at[idx].set(out, mode="drop")

        return jax.lax.cond(jnp.sum(end) <= M, compact, full, None)

    def _compact_rows(self, B: int) -> int:
        """Slots for the ending rows of a batch of B: 4× the expected B / horizon, plus 8."""
        return min(B, max(8, 4 * B // max(self.horizon, 1) + 8))

    def observe(self, state, tr: Transition):
        """Keep the option-end rows (own end or termination; not truncation) of this step."""
        if not self.uses_ends:
            return state
        end = tr.option_end | tr.terminated
        rows = EndRow(tr.s0, tr.next_obs, tr.z, tr.memory)
        state = state.replace(ends=replay.insert_masked(state.ends, rows, end))
        if self.spec.disc_passes > 0:
            n = state.new_ends + jnp.sum(end).astype(jnp.float32)  # (beyond the buffer's rows: overwritten)
            state = state.replace(new_ends=jnp.minimum(n, float(self.spec.end_buffer_size)))
        return state

    def _end_step_gate(self, state):
        """(step?, new count): with --disc-passes P, what trains on option-end rows steps once per
        batch_size / P new ends, so each row is in about P of its batches (VIC's Algorithm 1 trains
        q and p^C on each option once). Ends come in bursts (envs that reset together end their
        options together); the steps they are owed are taken on the updates that follow, one each."""
        if not (self.uses_ends and self.spec.disc_passes > 0):
            return None, state.new_ends
        need = self.spec.batch_size / self.spec.disc_passes
        go = state.new_ends >= need
        return go, jnp.where(go, state.new_ends - need, state.new_ends)

    @staticmethod
    def _gated(go, step, held):
        """`step` where `go`, else `held` (same arguments and outputs, no optimiser step): a
        `lax.cond`, so the skipped updates pay only the forward pass the metrics read."""
        return lambda *a: jax.lax.cond(go, step, held, *a)

    def update(self, state, b, key):
        return self._update(state, b, key)[:2]

    def _update(self, state, b, key):
        """(new state, metrics, log q(Ω|s') of the SAC batch `b` before the step, or None where
        the discriminator trains on option-end rows instead)."""
        s, m = self.spec, {}
        if self.uses_ends:
            e = replay.sample(state.ends, key, s.batch_size)
            w = jnp.full((s.batch_size,), (state.ends.size > 0).astype(jnp.float32))
            m["end_ready"] = (state.ends.size >= min(s.batch_size, s.end_buffer_size)).astype(jnp.float32)
        if self.at_end:
            x, z, wd, s0 = self.disc.features(e.s0, e.s_f, e.memory), e.z, w, e.s0
        else:
            x, z, wd, s0 = b.next_obs, b.z, jnp.ones(b.z.shape), b.s0
        go, new_ends = self._end_step_gate(state)
        gated = go is not None  # --disc-passes: what trains on end rows steps only where `go`
        disc_step = self.disc.step_with_log_q
        if gated and self.at_end:
            disc_step = self._gated(go, self.disc.step_with_log_q, self.disc.held_with_log_q)
        # log q before the step, from the step's own forward pass
        disc, dm, log_q = disc_step(state.disc, x, z, None if not self.at_end else wd)
        log_p = self.log_prior(state, s0, z)
        n = jnp.maximum(jnp.sum(wd), 1.0)
        m["mi_bits"] = jnp.sum(wd * (log_q - log_p)) / n / np.log(2.0)
        m["log_q_mean"] = jnp.sum(wd * log_q) / n
        m.update(dm)
        prior = state.prior
        if self.prior_net:
            lq = log_q if self.at_end else self.disc.log_q(state.disc.params, e.s_f, e.z)
            lp = log_p if self.at_end else self.log_prior(state, e.s0, e.z)
            ret = lq - lp if s.add_log_p else lq
            prior_step = self.prior_net.reinforce_step
            if gated:
                prior_step = self._gated(go, prior_step, self.prior_net.reinforce_held)
            prior, pm = prior_step(state.prior, e.s0, e.z, ret, w, s.prior_entropy_coef)
            m.update(pm)
            lp_all = self.prior_net.log_probs(state.prior.params, s0)
            ent = jnp.mean(-jnp.sum(jnp.exp(lp_all) * lp_all, -1))
        else:
            ent = jnp.log(state.k.astype(jnp.float32))
        m["prior_entropy"], m["effective_options"] = ent, jnp.exp(ent)
        if s.curriculum == "valor":
            m["valor_k"] = state.k.astype(jnp.float32)
        if gated:
            m["end_steps"] = go.astype(jnp.float32)
        return state.replace(disc=disc, prior=prior, new_ends=new_ends), m, (None if self.at_end else log_q)

    def reward_and_update(self, state, b, key):
        """Per-state q(Ω|s') (DIAYN, proposal): r_I from the discriminator step's own forward
        pass on the batch (`Classifier.step_with_log_q`); end-paid kinds: reward, then update."""
        if self.at_end:
            return super().reward_and_update(state, b, key)
        new, m, log_q = self._update(state, b, key)
        if self.spec.add_log_p:  # the prior before this step's update, as in `reward`
            log_q = log_q - self.log_prior(state, b.s0 if self.prior_net else None, b.z)
        return log_q, new, m

    def step_stats(self, state, tr: Transition):
        """Kinds with option ends (VIC, VALOR, the proposal): log q(Ω|x) of each option that ends
        in this step, scored by the discriminator / decoder of this moment (before it trains on the
        row: the r_I the option earns, without −log p; the proposal's per-state q on s_f, the
        return its prior is reinforced with), and whether Ω is its first choice, summed with their
        count. DIAYN (one option an episode, no end rows): nothing."""
        if not self.uses_ends:
            return {}

        def score(b):  # [n, 5]: log q, hit, 1 (the count: `_on_ends` zeroes rows that do not end),
            lq, hit = self.disc.log_q_and_hit(state.disc.params, self._x(b), b.z)  # log q − log p under
            lp = self.log_prior(state, b.s0 if self.prior_net else None, b.z)  # the prior of this moment,
            prior_hit = jnp.argmax(self.prior_logits(state, b.s0), -1) == b.z  # Ω = the prior's likeliest
            return jnp.stack([lq, hit, jnp.ones_like(lq), lq - lp, prior_hit.astype(lq.dtype)], -1)

        s = jnp.sum(self._on_ends(tr, score), 0)
        return {"fresh_sum": s[0], "fresh_hits": s[1], "fresh_n": s[2], "fresh_mi_sum": s[3],
                "fresh_prior_hits": s[4]}

    def interval_metrics(self, state, sums):
        """End-paid kinds: fresh_log_q = E[log q(Ω|x)], fresh_acc and fresh_mi_bits = E[log q −
        log p] / ln 2 (eq. 1b's r_I as each option ends, with the q and prior of that step: an
        estimate of I(Ω; s_f|s0) on options q has not trained on, above log2 K where the prior
        has moved away from options it drew) and fresh_prior_acc (Ω is the prior's likeliest option
        at s0: the accuracy of a guess without s_f, fresh_acc's baseline where the prior is not
        uniform) over the options that ended in this interval, each scored as it ended
        (`step_stats`), fresh_ends their number (the means are NaN where it is 0): the current
        policy's fresh options, which the discriminator has not trained on (on the end buffer's
        rows, disc_acc and mi_bits, it is optimistic). VALOR's curriculum gate is fresh_log_q:
        E[log P_D(c|τ)] over the interval's episodes under the current K, as VALOR's on-policy
        epoch, not over the buffer's older episodes of a smaller K."""
        if not self.uses_ends:
            return {}
        n = sums["fresh_n"]
        d = jnp.where(n > 0, n, jnp.nan)  # NaN where no option ended (as ep_return without episodes)
        return {"fresh_log_q": sums["fresh_sum"] / d, "fresh_acc": sums["fresh_hits"] / d, "fresh_ends": n,
                "fresh_mi_bits": sums["fresh_mi_sum"] / d / np.log(2.0),
                "fresh_prior_acc": sums["fresh_prior_hits"] / d}

    def curriculum_step(self, state, metrics):
        """VALOR: K ← min(int(1.5K + 1), K_max) when E[log P_D(c|τ)] over the interval's own
        episodes, each scored as it ended (`interval_metrics`), ≥ log 0.86."""
        if self.spec.curriculum != "valor":
            return state
        ok = (metrics.get("updates", 1.0) > 0) & (metrics.get("end_ready", 1.0) >= 1.0 - 1e-6) \
            & (metrics["fresh_ends"] > 0)
        k = next_k(state.k, metrics["fresh_log_q"], self.num_options, self.spec.k_threshold)
        return state.replace(k=jnp.where(ok, k, state.k))

    # --- evaluation -----------------------------------------------------------------------------
    def eval_accuracy(self, state, obs, z, valid):
        """obs [K, T, obs] (s_1..s_T of one deterministic episode per option, Ω held fixed),
        valid [K, T] → per-option accuracy. `s0_sf`: options cut into segments of the horizon L
        (a learned option is scored at its cap), s0 of the first ≈ s_1 (s_0 is not recorded);
        `trajectory`: the episode's points as in training (s_0 ≈ s_1)."""
        lp = lambda x: self.disc.log_probs(state.disc.params, x)
        if not self.at_end:
            hit = (jnp.argmax(lp(obs), -1) == z[:, None]) & valid
            return jnp.sum(hit, 1) / jnp.maximum(jnp.sum(valid, 1), 1)
        if self.spec.disc_input == "trajectory":
            mem = self.disc.points_from_rollout(obs, valid)
            return (jnp.argmax(lp(self.disc.features(None, None, mem)), -1) == z).astype(jnp.float32)
        T, L = obs.shape[1], self.horizon
        last = jnp.maximum(jnp.sum(valid, 1) - 1, 0)[:, None]  # [K, 1]
        start = jnp.arange(0, T, L)[None]  # [1, J]
        i_f = jnp.minimum(start + L - 1, last)
        i_0 = jnp.minimum(jnp.maximum(start - 1, 0), last)
        take = lambda i: jnp.take_along_axis(obs, i[..., None], 1)
        seg_ok = start <= last
        pred = jnp.argmax(lp(jnp.concatenate([take(i_0), take(i_f)], -1)), -1)
        hit = (pred == z[:, None]) & seg_ok
        return jnp.sum(hit, 1) / jnp.maximum(jnp.sum(seg_ok, 1), 1)


def from_config(cfg, obs_size: int) -> OptionObjective:
    """Build the objective from a `Config` (switches resolved from --algo where 'auto')."""
    ax = resolve_axes(cfg)
    spec = OptionSpec(
        num_options=cfg.num_skills, prior=ax["prior"], duration=ax["duration"],
        disc_input=ax["disc_input"], curriculum=ax["curriculum"], option_length=cfg.option_length,
        max_option_length=cfg.max_option_length, episode_length=cfg.episode_length,
        traj_points=cfg.traj_points, hidden=tuple(cfg.disc_hidden), disc_lr=cfg.disc_lr,
        prior_lr=cfg.prior_lr, prior_entropy_coef=cfg.prior_entropy_coef, add_log_p=cfg.add_log_p,
        lstm_hidden=cfg.lstm_hidden, k_init=cfg.curriculum_k_init,
        k_threshold=cfg.curriculum_threshold, end_buffer_size=end_buffer_rows(cfg),
        batch_size=cfg.batch_size, disc_passes=cfg.disc_passes)
    return OptionObjective(spec, obs_size)
