"""The training step: pure functions of a static description (`Spec`: env, learner, objective,
sizes) and the state (`TrainState`), for one seed on one device. One iteration, as brax's SAC
`training_step` reads:

    act: policy(obs ⊕ Ω) → env step (vmapped) → option bookkeeping (end? new Ω from the prior)
    → insert the Transition (true s_{t+1}) → U × [sample → r_I = objective.reward → SAC update
    → objective.update]

`fill` scans the iterations before min_replay (env steps alone), `chunk` one logging interval of
training iterations; `layout.py` runs either over stacked seeds or split over devices.

`Spec.schedule` orders an iteration's parts (`overlap` and `interleave` train alike to float
rounding; `serial` samples the buffer one iteration fresher):

- `serial`: as above;
- `overlap`: the U updates sample the buffer as it was before this step's insert (the freshest
  num_envs rows join one iteration later), so they do not wait for the env step and a GPU may run
  the two side by side;
- `interleave`: overlap's order, with the env's physics substeps inside the update loop.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
from flax import struct

from jaxskills.envs.wrappers import VecEnv, VecState
from jaxskills.objectives.base import Objective, OptionState, Transition, mean_option_length, option_end_sums
from jaxskills.rl import replay
from jaxskills.rl.sac import SAC, Batch, SACState


@struct.dataclass
class TrainState:
    sac: SACState
    obj: Any
    env: VecState
    opt: OptionState
    buffer: replay.ReplayState
    key: jax.Array
    iteration: jax.Array  # [] int32 iterations done, the fill-up's too (env steps: × num_envs)


@dataclass(frozen=True)
class Tuning:
    """How the compiled program is laid out; the numbers are the same (to float rounding)."""

    # updates per trip of the update loop; None: 2 on a GPU (adjacent updates' independent kernels
    # overlap in one CUDA graph: +5 % at the peer config on an H100; 4 gave no more), 1 on the CPU
    update_unroll: Optional[int] = None
    # --schedule interleave: at most this many updates beside each physics substep (the k updates
    # of a trip are unrolled: uncapped, 2048 envs with spring's 16 substeps put 31 in a trip and
    # compiled in 121 s on an H100)
    interleave_max: int = 4
    # an iteration's batches (and SAC's inputs and noise) are drawn at once up to this many floats
    # (256 MB), else in blocks of updates
    presample_floats: int = 2**26


def _as_is(tree, axis: int = 0):
    return tree


@dataclass(frozen=True, eq=False)
class Spec:
    """What a run's step is made of, fixed for the run; every array lives in `TrainState`."""

    venv: VecEnv
    sac: SAC
    objective: Objective
    schedule: str  # serial | overlap | interleave
    batch_size: int
    updates_per_iter: int  # U: the updates of an iteration that updates
    update_every: int  # 1, or (fewer than one update per iteration) update on every n-th iteration only
    update_unroll: int  # updates per trip of the update loop
    buffer_capacity: int  # a multiple of num_envs: every insert is one contiguous in-place slice
    min_rows: int  # rows in the buffer before the first update
    iters_per_chunk: int
    random_steps: int  # env steps of uniform actions at the start
    tuning: Tuning = Tuning()
    # where a sampled batch's rows go (tree, row axis) -> tree: as they are, or, from the layout
    # (`Layout.split_rows`), split over the devices
    split_rows: Callable = _as_is

    @property
    def num_envs(self) -> int:
        return self.venv.num_envs

    @property
    def act_size(self) -> int:
        return self.venv.action_size

    @property
    def ahead(self) -> int:
        """Rows the first training iteration inserts before it samples (serial: its own)."""
        return self.num_envs if self.schedule == "serial" else 0

    @property
    def fill_iters(self) -> int:
        """Iterations `fill` runs from an empty buffer: the first training iteration samples min_rows rows."""
        return max(0, -(-(self.min_rows - self.ahead) // self.num_envs))


# --- state ------------------------------------------------------------------------------
def init(spec: Spec, key) -> TrainState:
    """One seed's fresh state: env reset, networks, first options, an empty buffer."""
    k_env, k_sac, k_obj, k_z, key = jax.random.split(key, 5)
    env = spec.venv.reset(k_env)
    obj = spec.objective.init(k_obj)
    s0 = env.env.obs
    z = spec.objective.sample_option(obj, k_z, s0)
    n = spec.num_envs
    opt = OptionState(z, s0, jnp.zeros(n, jnp.int32), jax.vmap(spec.objective.init_memory)(s0))
    f = jnp.zeros(n, bool)
    rows = Transition(env.env.obs, jnp.zeros((n, spec.sac.action_size)), env.env.obs, opt.z, opt.s0, opt.t,
                      jnp.zeros(n), f, f, f, opt.memory)
    buf = replay.init(jax.tree.map(lambda x: x[0], rows), spec.buffer_capacity, flat=True)  # one gather per sample
    return TrainState(spec.sac.init(k_sac), obj, env, opt, buf, key, jnp.zeros((), jnp.int32))


# --- the parts of an iteration, in the order it runs them ---------------------------------
def act(spec: Spec, ts: TrainState, key):
    """The policy's sampled action on the current obs ⊕ Ω (uniform for the first random_steps);
    also the keys of the env step and of new options."""
    o = ts.opt
    k_act, k_env, k_z, k_rand = jax.random.split(key, 4)
    x = spec.objective.policy_input(ts.env.env.obs, o.z, o.t)
    a = spec.sac.act(ts.sac.policy, x, k_act)
    if spec.random_steps > 0:
        rand = jax.random.uniform(k_rand, a.shape, minval=-1.0, maxval=1.0)
        a = jnp.where(ts.iteration * spec.num_envs < spec.random_steps, rand, a)
    return a, k_env, k_z


def env_step(spec: Spec, env: VecState, a, key):
    """One vmapped env step on the env's part of the policy's output a."""
    return spec.venv.step(env, a[..., :spec.act_size], key)


def option_bookkeeping(spec: Spec, ts: TrainState, a, env: VecState, out, key):
    """After the env step: the Transition (true s_{t+1}) and the options, a new Ω (from the prior,
    with `key`) where an episode or the option ended. Returns (OptionState, Transition)."""
    obj, o = spec.objective, ts.opt
    t = o.t + 1
    own_end = obj.option_ends(ts.obj, o.replace(t=t), out.next_obs, a)
    mem = jax.vmap(obj.update_memory)(o.memory, out.next_obs, t)
    tr = Transition(ts.env.env.obs, a, out.next_obs, o.z, o.s0, t, out.reward, out.terminated,
                    out.truncated, own_end, mem)
    # a new option after every reset, and where the option ended by itself (s0 <- s_f)
    new = out.done | own_end
    s0 = jnp.where(out.done[:, None], env.env.obs, out.next_obs)
    z = obj.sample_option(ts.obj, key, s0)
    sel = lambda m, a, b: jnp.where(m.reshape(m.shape + (1,) * (a.ndim - 1)), a, b)
    opt = OptionState(
        sel(new, z, o.z), sel(new, s0, o.s0), jnp.where(new, 0, t),
        jax.tree.map(partial(sel, new), jax.vmap(obj.init_memory)(s0), mem))
    return opt, tr


def insert(spec: Spec, buf: replay.ReplayState, obj_state, tr: Transition):
    """The step's rows into the replay buffer, and to the objective (e.g. its option-end rows)."""
    return replay.insert(buf, tr), spec.objective.observe(obj_state, tr)


def transition(spec: Spec, ts: TrainState, key):
    """Act, env step, option bookkeeping, as an iteration without updates runs them: (env,
    OptionState, Transition, StepOut)."""
    a, k_step, k_z = act(spec, ts, key)
    env, out = env_step(spec, ts.env, a, k_step)
    return (env, *option_bookkeeping(spec, ts, a, env, out, k_z), out)


# --- updates ------------------------------------------------------------------------------
def sac_inputs(spec: Spec, b: Transition):
    """What SAC sees of sampled rows [..., B]: x [..., 2, B, in] (obs ⊕ Ω (⊕ time left) at s,
    then at s') and the bootstrap mask [..., B]."""
    o = spec.objective
    x = jnp.stack([o.policy_input(b.obs, b.z, b.t - 1), o.policy_input(b.next_obs, b.z, b.t)], -3)
    return x, o.bootstrap_mask(b)


def presample(spec: Spec, buf: replay.ReplayState, k_batch, k_noise, keys):
    """What len(keys) updates consume, drawn at once (one gather, one RNG call): (their keys, the
    batches [n, B], SAC's inputs, SAC's noise [n, 2B, act])."""
    n, B = keys.shape[0], spec.batch_size
    b = replay.sample(buf, k_batch, (n, B))
    return keys, b, sac_inputs(spec, b), jax.random.normal(k_noise, (n, 2 * B, spec.sac.action_size))


def update(spec: Spec, learner, xs):
    """One gradient step of SAC and of the objective on one presampled batch. learner = (SAC,
    objective, buffer) states; xs = (key, batch, SAC inputs, noise)."""
    sac, obj, buf = learner
    key, b, (x, mask), noise = xs
    k_sac, k_obj = jax.random.split(key, 3)[1:]
    b, mask = spec.split_rows((b, mask))
    x = spec.split_rows(x, axis=1)
    o = spec.objective
    # r_I with the objective's networks before this step's update (recomputed at sample time)
    r, obj, m_obj = o.reward_and_update(obj, b, k_obj)
    r = jax.lax.stop_gradient(r)
    sb = Batch(x[0], b.action, r, mask, x[1])
    sac, m_sac = spec.sac.update(sac, sb, k_sac, noise) if o.trains_policy else (sac, {})
    return (sac, obj, buf), {**m_sac, **m_obj, "reward_intrinsic": jnp.mean(r)}


def floats_per_update(spec: Spec, buf) -> int:
    """Floats one update's presampled batch takes: its rows, SAC's inputs, its noise."""
    row = sum(x.size // x.shape[0] for x in jax.tree.leaves(buf.data))
    per_row = row + 2 * spec.objective.policy_input_size + 2 * spec.sac.action_size + 1
    return spec.batch_size * per_row


def update_block(spec: Spec, buf) -> int:
    """Updates whose batches are drawn at once: U if all fit in `Tuning.presample_floats`, else
    the largest divisor of U that fits (at least 1)."""
    U, f = spec.updates_per_iter, floats_per_update(spec, buf)
    return max([d for d in range(1, U + 1) if U % d == 0 and d * f <= spec.tuning.presample_floats] or [1])


def interleave_per_substep(spec: Spec) -> int:
    """k: updates beside each physics substep under `--schedule interleave` (the rest run after)."""
    return min((spec.updates_per_iter - 1) // max(spec.venv.n_substeps, 1), spec.tuning.interleave_max)


def updates(spec: Spec, learner, key, physics=None):
    """The iteration's U updates: (learner, the first update's metrics, physics).

    The batches, SAC's inputs and its noise are drawn for all U at once (the buffer does not
    change during the updates), or, past `Tuning.presample_floats`, for blocks of updates. The
    metrics are those of the first update (peeled off the loop): the other U − 1 compute none
    (XLA drops their metric-only kernels), which matters on a GPU, where a small step is bound by
    its number of kernels. physics = (env action, physics state): `interleave` steps the env's
    physics substeps beside the updates (`beside_substeps`) and returns the last one's state."""
    U, buf = spec.updates_per_iter, learner[2]
    blk = update_block(spec, buf)
    k_b, k_n, k_u = jax.random.split(key, 3)
    keys = jax.random.split(k_u, U)
    if blk == U:
        xs = presample(spec, buf, k_b, k_n, keys)
    else:  # blocks: the first drawn here, the others inside the loop over blocks
        nb = U // blk
        kbs, kns = jax.random.split(k_b, nb), jax.random.split(k_n, nb)
        kus = keys.reshape((nb, blk) + keys.shape[1:])
        xs = presample(spec, buf, kbs[0], kns[0], kus[0])
    learner, m = update(spec, learner, jax.tree.map(lambda v: v[0], xs))
    done = 1  # updates of the block run so far
    if physics is not None:
        learner, physics, done = beside_substeps(spec, learner, xs, physics)
    if done < blk:
        learner = update_loop(spec, learner, jax.tree.map(lambda v: v[done:], xs))
    if blk < U:
        later = (kbs[1:], kns[1:], kus[1:])
        learner = jax.lax.scan(lambda c, k: (update_loop(spec, c, presample(spec, buf, *k)), None), learner, later)[0]
    return learner, m, physics


def update_loop(spec: Spec, learner, xs):
    """`update` on each of the presampled xs in turn (a scan, `update_unroll` updates a trip)."""
    return jax.lax.scan(lambda c, x: (update(spec, c, x)[0], None), learner, xs, unroll=spec.update_unroll)[0]


def beside_substeps(spec: Spec, learner, xs, physics):
    """Updates 2.. of xs with the env's S physics substeps: S trips of k updates and one substep,
    independent chains of kernels that a GPU runs side by side. Returns (learner, the last
    substep's physics state, the updates of xs run so far: 1 + S k)."""
    a, p = physics
    S, k = spec.venv.n_substeps, interleave_per_substep(spec)

    def trip(c, x):
        c_upd, q = c
        for j in range(k):
            c_upd = update(spec, c_upd, jax.tree.map(lambda v: v[j], x))[0]
        return (c_upd, spec.venv.substep(q, a)), None

    trips = jax.tree.map(lambda v: v[1:1 + S * k].reshape((S, k) + v.shape[1:]), xs)
    (learner, p), _ = jax.lax.scan(trip, (learner, p), trips)
    return learner, p, 1 + S * k


def due_updates(spec: Spec, learner, key, it):
    """`updates`, or, with fewer than one update per iteration, on every update_every-th iteration
    only (zero metrics on the others): (learner, metrics, whether they ran)."""
    if spec.update_every == 1:
        return (*updates(spec, learner, key)[:2], jnp.asarray(True))
    run = it % spec.update_every == 0
    some = lambda c, k: updates(spec, c, k)[:2]
    m_shape = jax.eval_shape(some, learner, key)[1]
    skip = lambda c, k: (c, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), m_shape))
    return (*jax.lax.cond(run, some, skip, learner, key), run)


# --- one iteration: filling the buffer, then training -------------------------------------
def fill_iteration(spec: Spec, ts: TrainState):
    """An iteration before min_replay: act, env step, option bookkeeping, insert; whether its rows are finite."""
    key, k_env, _ = jax.random.split(ts.key, 3)  # as a training iteration splits it
    env, opt, tr, _ = transition(spec, ts, k_env)
    buf, obj = insert(spec, ts.buffer, ts.obj, tr)
    return TrainState(ts.sac, obj, env, opt, buf, key, ts.iteration + 1), all_finite(tr)


def iteration(spec: Spec, ts: TrainState):
    """A training iteration: (state, (update metrics, per-iteration sums)). The schedule places the
    updates: `serial` after the insert; `overlap` and `interleave` beside the env step, on the
    buffer and the objective as they were before this step's rows."""
    key, k_env, k_upd = jax.random.split(ts.key, 3)
    it = ts.iteration + 1
    learner = (ts.sac, ts.obj, ts.buffer)
    # act: the policy's action on obs ⊕ Ω, with the networks as they were before this iteration
    a, k_step, k_z = act(spec, ts, k_env)
    # env step (overlap, interleave: with the updates beside it)
    if spec.schedule == "serial":
        env, out = env_step(spec, ts.env, a, k_step)
    else:
        env, out, (learner, m, updated) = env_step_beside_updates(spec, ts, a, k_step, learner, k_upd, it)
    # option bookkeeping: the Transition (true s_{t+1}); a new Ω where the episode or the option ended
    opt, tr = option_bookkeeping(spec, ts, a, env, out, k_z)
    # insert: the rows into the buffer, and to the objective
    sac, obj, buf = learner
    buf, obj = insert(spec, buf, obj, tr)
    # updates (serial): U × [sample, r_I, SAC update, objective update], this step's rows included
    if spec.schedule == "serial":
        (sac, obj, buf), m, updated = due_updates(spec, (sac, obj, buf), k_upd, it)
    return TrainState(sac, obj, env, opt, buf, key, it), (m, step_sums(spec, ts, tr, out, updated))


def env_step_beside_updates(spec: Spec, ts: TrainState, a, key, learner, k_upd, it):
    """The env step and the iteration's updates, independent of each other so that a GPU runs them
    side by side: (env, StepOut, (learner, metrics, whether the updates ran)). `overlap`: the two
    apart; `interleave`: the env's physics substeps inside the update loop (it needs at least one
    update per substep, so it updates on every iteration)."""
    if spec.schedule == "overlap":
        learned = due_updates(spec, learner, k_upd, it)
        return (*env_step(spec, ts.env, a, key), learned)
    a_env = a[..., :spec.act_size]
    learner, m, physics = updates(spec, learner, k_upd, (a_env, spec.venv.step_begin(ts.env, a_env)))
    env, out = spec.venv.step_end(ts.env, a_env, physics, key)
    return env, out, (learner, m, jnp.asarray(True))


def step_sums(spec: Spec, ts: TrainState, tr: Transition, out, updated) -> dict:
    """The iteration's sums that `chunk` adds up over the interval: episodes ended, their returns
    and lengths, option ends, whether the rows are finite, the objective's `step_stats`."""
    done = out.done.astype(jnp.float32)
    return {"updated": updated.astype(jnp.float32), "episodes": jnp.sum(done),
            "ep_return_sum": jnp.sum(done * out.ep_return),
            "ep_length_sum": jnp.sum(done * out.ep_length),
            "x_speed_sum": jnp.sum(jnp.abs(out.x_vel)),  # how much the options move
            **option_end_sums(tr, out.done),
            "rows_finite": all_finite(tr),  # a NaN state must not pass into the buffer unseen
            **spec.objective.step_stats(ts.obj, tr)}


# --- the compiled programs ----------------------------------------------------------------
def fill(spec: Spec, ts: TrainState):
    """`fill_iters` iterations without updates, from an empty buffer to min_replay rows (as brax's
    SAC prefills its buffer); returns the state and whether every row is finite."""
    ts, finite = jax.lax.scan(lambda c, _: fill_iteration(spec, c), ts, None, spec.fill_iters)
    return ts, jnp.all(finite)


def chunk(spec: Spec, ts: TrainState):
    """`iters_per_chunk` training iterations; returns the state and the interval's metrics."""
    ts, (m, s) = jax.lax.scan(lambda c, _: iteration(spec, c), ts, None, spec.iters_per_chunk)
    w = s["updated"]
    nw = jnp.maximum(jnp.sum(w), 1.0)
    out = {k: jnp.sum(v * w) / nw for k, v in m.items()}
    ne = jnp.sum(s["episodes"])
    out["ep_return"] = jnp.where(ne > 0, jnp.sum(s["ep_return_sum"]) / jnp.maximum(ne, 1), jnp.nan)
    out["ep_length"] = jnp.where(ne > 0, jnp.sum(s["ep_length_sum"]) / jnp.maximum(ne, 1), jnp.nan)
    out["x_speed"] = jnp.sum(s["x_speed_sum"]) / (spec.iters_per_chunk * spec.num_envs)
    out["mean_option_length"] = mean_option_length({k: jnp.sum(s[k]) for k in ("option_ends", "option_length_sum")})
    out["updates"] = jnp.sum(w) * spec.updates_per_iter
    out.update(spec.objective.interval_metrics(ts.obj, {k: jnp.sum(v) for k, v in s.items()}))
    ts = ts.replace(obj=spec.objective.curriculum_step(ts.obj, out))
    # the networks, the losses and the rows this interval stored (env observations, rewards)
    out["finite"] = all_finite((ts.sac, ts.obj)) & jnp.all(s["rows_finite"]) & jnp.all(
        jnp.array([jnp.isfinite(v) for k, v in m.items()]))
    return ts, out


def all_finite(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
              if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)]
    return jnp.all(jnp.array(leaves)) if leaves else jnp.array(True)
