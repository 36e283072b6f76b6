"""The one fused trainer shared by every objective.

First the buffer fills to min_replay (`fill`: env steps alone, one compiled scan), then each
logging interval is one compiled scan of training iterations (`chunk`):

    act: policy(obs ⊕ Ω) → env step (vmapped) → option bookkeeping (end? new Ω from the prior)
    → insert the Transition (true s_{t+1}) → U × [sample → r_I = objective.reward → SAC update
    → objective.update]

`--schedule` orders an iteration's parts (`overlap` and `interleave` train alike to float
rounding; `serial` samples the buffer one iteration fresher): `serial` as above; `overlap`: the U updates sample the buffer as it was before this
step's insert (the freshest num_envs rows join one iteration later), so they do not wait for the
env step and a GPU may run the two side by side; `interleave`: also the env's physics substeps
inside the update loop; `auto`: interleave where it can run on one GPU, else overlap.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, partial
from typing import Any, Optional

import jax
import jax.numpy as jnp
from flax import struct

from jaxskills.envs import make_env
from jaxskills.envs.rollout import last_valid, reset_batch, rollout
from jaxskills.envs.wrappers import VecState
from jaxskills.objectives.base import OptionState, Transition, mean_option_length, option_end_sums
from jaxskills.objectives.registry import make_objective
from jaxskills.rl import replay
from jaxskills.rl.sac import SAC, Batch, SACConfig, SACState
from jaxskills.train.config import Config, resolve_auto, validate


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


def data_mesh(devices: int):
    """A 1-D mesh ("data") over the first `devices` local devices (0: all), or None for one."""
    n = jax.local_device_count() if devices == 0 else devices
    if n <= 1:
        return None
    import numpy as np
    from jax.sharding import Mesh

    if n > jax.local_device_count():
        raise ValueError(f"--devices {devices}: only {jax.local_device_count()} local devices")
    return Mesh(np.array(jax.local_devices()[:n]), ("data",))


class Trainer:
    """Static description of a run (env, learner, objective); state lives in `TrainState`."""

    def __init__(self, cfg: Config, tuning: Tuning = Tuning()):
        validate(cfg)
        cfg = resolve_auto(cfg)
        self.cfg, self.tuning = cfg, tuning
        self.venv = make_env(cfg.env, cfg.backend, cfg.episode_length, cfg.num_envs)
        self.obs_size = self.venv.observation_size
        self.act_size = self.venv.action_size
        self.objective = make_objective(cfg, self.obs_size)
        sc = SACConfig(tuple(cfg.hidden), cfg.lr, cfg.gamma, cfg.tau, cfg.alpha, cfg.auto_alpha)
        # the policy may output more than the env's actions (a learned stop decision)
        self.sac = SAC(sc, self.objective.policy_input_size, self.act_size + self.objective.extra_action_size,
                       flat=cfg.flat_params)
        disc = getattr(self.objective, "disc", None)
        if disc is not None:  # one parameter vector per network (one Adam kernel each)
            disc.flat = cfg.flat_params
        u = cfg.updates_per_iter
        self.updates_per_iter = int(round(u)) if u >= 1 else 1
        self.update_every = 1 if u >= 1 else int(round(1 / u))
        cpu = jax.default_backend() == "cpu"
        self.update_unroll = tuning.update_unroll or (1 if cpu else 2)
        n = cfg.num_envs
        self.iters_per_chunk = max(1, cfg.log_every // n)
        self.total_iters = -(-cfg.total_steps // n)
        # a multiple of num_envs, so every insert is one contiguous in-place slice
        self.buffer_capacity = max(n, cfg.buffer_size // n * n)
        # rows before the first update: min_replay, or all the buffer holds if rounding made it smaller
        self.min_rows = min(cfg.min_replay, self.buffer_capacity)
        self.mesh = data_mesh(cfg.devices)
        self.schedule = self._resolve_schedule(cfg.schedule, cpu)
        # iterations `fill` runs from an empty buffer: the first training iteration samples
        # min_rows rows (serial: its own rows included; overlap: the buffer before its insert)
        self._ahead = 0 if self.schedule != "serial" else n
        self.fill_iters = max(0, -(-(self.min_rows - self._ahead) // n))
        # training intervals of a fresh run: past the fill, to total_steps (at least one)
        self.num_chunks = max(1, -(-(self.total_iters - self.fill_iters) // self.iters_per_chunk))
        self.chunk = jax.jit(self._chunk, donate_argnums=0)
        self.fill = jax.jit(self._fill, donate_argnums=0)

    def _resolve_schedule(self, schedule: str, cpu: bool) -> str:
        if schedule == "auto":  # the `fast` preset: interleave where it can, on one GPU (no mesh)
            return "interleave" if not cpu and self.mesh is None and not self.interleave_problems() else "overlap"
        if schedule == "interleave":
            why = self.interleave_problems()
            if why:
                raise ValueError("--schedule interleave can't run here: " + "; ".join(why))
        return schedule

    def needs_fill(self, ts: TrainState) -> bool:
        """Whether ts's buffer holds too few rows for a training iteration (a fresh state, or one
        restored without its buffer), so that `fill` must run first."""
        return int(ts.buffer.size) + self._ahead < self.min_rows

    @property
    def steps_per_chunk(self) -> int:
        return self.iters_per_chunk * self.cfg.num_envs

    # --- state --------------------------------------------------------------------------
    def init(self, seed: int | None = None) -> TrainState:
        seed = self.cfg.seed if seed is None else seed
        return jax.jit(self._init)(jax.random.PRNGKey(seed))

    def _init(self, key) -> TrainState:
        k_env, k_sac, k_obj, k_z, key = jax.random.split(key, 5)
        env = self.venv.reset(k_env)
        obj = self.objective.init(k_obj)
        s0 = env.env.obs
        z = self.objective.sample_option(obj, k_z, s0)
        n = self.cfg.num_envs
        opt = OptionState(z, s0, jnp.zeros(n, jnp.int32), jax.vmap(self.objective.init_memory)(s0))
        row = jax.tree.map(lambda x: x[0], self._transition_example(env, opt))
        buf = replay.init(row, self.buffer_capacity, flat=True)  # one gather per sample
        return TrainState(self.sac.init(k_sac), obj, env, opt, buf, key, jnp.zeros((), jnp.int32))

    def _transition_example(self, env, opt):
        n = self.cfg.num_envs
        f = jnp.zeros(n, bool)
        return Transition(env.env.obs, jnp.zeros((n, self.sac.action_size)), env.env.obs, opt.z, opt.s0,
                          opt.t, jnp.zeros(n), f, f, f, opt.memory)

    # --- many seeds in one compiled step (vmap over a leading seed axis) -----------------
    def init_seeds(self, seeds) -> TrainState:
        """S independent TrainStates stacked on a leading axis (the iteration counter shared)."""
        # one seed at a time, then stacked, not jit(vmap(_init)): a vmapped init batches the orthogonal
        # initialisers' QRs (VALOR's LSTM decoder: 8 of 64×64), and on the CPU (jaxlib 0.10.2) several
        # independent batched LAPACK QRs in one program hang it forever, every thread idle (docs/RUNS.md)
        init = jax.jit(self._init)
        per = [init(jax.random.PRNGKey(int(s))) for s in seeds]  # as a lone run of seed s
        ts = jax.tree.map(lambda *x: jnp.stack(x), *per)
        buf = ts.buffer.replace(pos=ts.buffer.pos[0], size=ts.buffer.size[0])
        return ts.replace(iteration=ts.iteration[0], buffer=buf)

    def _seed_axes(self, ts):
        # everything per seed but the counter: the `update_every` cond stays a real cond
        axes = jax.tree.map(lambda _: 0, ts)
        # ...and the ring index: all seeds insert alike, so the insert stays an in-place slice
        buf = axes.buffer.replace(pos=None, size=None)
        return axes.replace(iteration=None, buffer=buf)

    def chunk_seeds(self, ts: TrainState):
        """`chunk` for all seeds at once; metrics get a leading seed axis."""
        return self._seeds_chunk(ts)

    def fill_seeds(self, ts: TrainState):
        """`fill` for all seeds at once."""
        return self._seeds_fill(ts)

    @cached_property
    def _seeds_chunk(self):
        return self._jit_seeds(self._chunk)

    @cached_property
    def _seeds_fill(self):
        return self._jit_seeds(self._fill)

    def _jit_seeds(self, fn):
        axes = self._seed_axes(jax.eval_shape(self._init, jax.random.PRNGKey(0)))
        return jax.jit(jax.vmap(fn, in_axes=(axes,), out_axes=(axes, 0)), donate_argnums=0)

    # --- what the host loop, the report and finetuning use: --num-seeds aware -------------
    @property
    def seeds(self) -> list:
        """The seeds this run trains: --seed, --seed + 1, ..., --seed + --num-seeds − 1."""
        return [self.cfg.seed + i for i in range(self.cfg.num_seeds)]

    def init_state(self, seed: int | None = None) -> TrainState:
        """The run's fresh state: one seed, or `seeds` stacked (--num-seeds > 1), placed on the
        devices (--devices > 1: envs split across them, see `place`). `seed` replaces --seed."""
        seed = self.cfg.seed if seed is None else seed
        n = self.cfg.num_seeds
        ts = self.init(seed) if n == 1 else self.init_seeds([seed + i for i in range(n)])
        return self.place(ts)

    # --- several devices: SPMD through jax.sharding (GSPMD partitions the one compiled step) ---
    def place(self, ts: TrainState) -> TrainState:
        """--devices D > 1: env and option states split along num_envs over a 1-D mesh ("data"),
        everything else (networks, optimisers, replay buffer, keys) replicated. In the step,
        each sampled batch is split along its rows (`_update`), so each device computes the
        losses of its rows and XLA all-reduces the gradients; the buffer stays replicated so
        the insert is one all-gather of num_envs rows and sampling needs no communication."""
        if self.mesh is None:
            return ts
        return jax.device_put(ts, self.shardings(ts))

    def shardings(self, ts):
        from jax.sharding import NamedSharding, PartitionSpec as P

        rep, split = NamedSharding(self.mesh, P()), NamedSharding(self.mesh, P("data"))
        n = self.cfg.num_envs
        per_env = lambda x: split if getattr(x, "ndim", 0) >= 1 and x.shape[0] == n else rep
        sh = jax.tree.map(lambda _: rep, ts)
        return sh.replace(env=jax.tree.map(per_env, ts.env), opt=jax.tree.map(per_env, ts.opt))

    def _split_rows(self, tree, axis: int = 0):
        if self.mesh is None:
            return tree
        from jax.sharding import NamedSharding, PartitionSpec as P

        spec = P(*([None] * axis + ["data"]))
        return jax.lax.with_sharding_constraint(tree, NamedSharding(self.mesh, spec))

    def state_template(self):
        """Shapes and dtypes of `init_state()` (for restoring a checkpoint; nothing allocated)."""
        if self.cfg.num_seeds == 1:
            return jax.eval_shape(self._init, jax.random.PRNGKey(0))
        # the seeds stay Python ints (init_seeds makes each seed's key from int(s))
        return jax.eval_shape(lambda: self.init_seeds(self.seeds))

    @cached_property
    def train_chunk(self):
        """The jitted (donating) `chunk` for `init_state()`'s layout (stacked seeds, or sharded
        over devices): state → (state, the interval's metrics)."""
        if self.cfg.num_seeds > 1:
            return self._seeds_chunk
        return self.chunk if self.mesh is None else self._jit_sharded(self._chunk)

    @cached_property
    def train_fill(self):
        """The jitted (donating) `fill` for `init_state()`'s layout: state → (state, finite)."""
        if self.cfg.num_seeds > 1:
            return self._seeds_fill
        return self.fill if self.mesh is None else self._jit_sharded(self._fill)

    def _jit_sharded(self, fn):
        from jax.sharding import NamedSharding, PartitionSpec as P

        sh = self.shardings(self.state_template())
        return jax.jit(fn, donate_argnums=0, in_shardings=(sh,), out_shardings=(sh, NamedSharding(self.mesh, P())))

    def seed_state(self, ts: TrainState, i: int = 0) -> TrainState:
        """Seed i's own TrainState out of a stacked one (identity for a single-seed run)."""
        if self.cfg.num_seeds == 1:
            if i != 0:
                raise ValueError(f"seed index {i}: this run trained one seed (--num-seeds 1)")
            return ts
        if not 0 <= i < self.cfg.num_seeds:
            raise ValueError(f"seed index {i}: must be in [0, --num-seeds ({self.cfg.num_seeds}))")
        axes = self._seed_axes(ts)
        return jax.tree.map(lambda a, x: x if a is None else x[i], axes, ts, is_leaf=lambda v: v is None)

    # --- the loop's steps, in the order an iteration runs them ----------------------------
    def _act(self, ts: TrainState, key):
        """The policy's sampled action on the current obs ⊕ Ω (uniform for the first
        random_steps); also the keys of the env step and of new options."""
        o = ts.opt
        k_act, k_env, k_z, k_rand = jax.random.split(key, 4)
        x = self.objective.policy_input(ts.env.env.obs, o.z, o.t)
        a = self.sac.act(ts.sac.policy, x, k_act)
        if self.cfg.random_steps > 0:
            rand = jax.random.uniform(k_rand, a.shape, minval=-1.0, maxval=1.0)
            a = jnp.where(ts.iteration * self.cfg.num_envs < self.cfg.random_steps, rand, a)
        return a, k_env, k_z

    def _env_step(self, ts: TrainState, key):
        """Act, one vmapped env step, option bookkeeping: (new env, new opt, Transition, StepOut)."""
        a, k_env, k_z = self._act(ts, key)
        env, out = self.venv.step(ts.env, a[..., :self.act_size], k_env)
        return self._options_after(ts, a, env, out, k_z)

    def _options_after(self, ts: TrainState, a, env, out, k_z):
        """Option bookkeeping after the env step: the Transition (true s_{t+1}), a new Ω where
        an episode or the option ended."""
        obj, o = self.objective, ts.opt
        obs = ts.env.env.obs
        t = o.t + 1
        own_end = obj.option_ends(ts.obj, o.replace(t=t), out.next_obs, a)
        mem = jax.vmap(obj.update_memory)(o.memory, out.next_obs, t)
        tr = Transition(obs, a, out.next_obs, o.z, o.s0, t, out.reward, out.terminated,
                        out.truncated, own_end, mem)
        # a new option after every reset, and where the option ended by itself (s0 <- s_f)
        new = out.done | own_end
        s0 = jnp.where(out.done[:, None], env.env.obs, out.next_obs)
        z = obj.sample_option(ts.obj, k_z, s0)
        sel = lambda m, a, b: jnp.where(m.reshape(m.shape + (1,) * (a.ndim - 1)), a, b)
        opt = OptionState(
            sel(new, z, o.z), sel(new, s0, o.s0), jnp.where(new, 0, t),
            jax.tree.map(partial(sel, new), jax.vmap(obj.init_memory)(s0), mem))
        return env, opt, tr, out

    def _insert(self, buf, obj_state, tr: Transition):
        """The step's rows into the replay buffer, and to the objective (e.g. its option-end rows)."""
        return replay.insert(buf, tr), self.objective.observe(obj_state, tr)

    def _inputs(self, b):
        """What SAC sees of sampled rows [..., B]: x [..., 2, B, in] (obs ⊕ Ω (⊕ time left) at s,
        then at s') and the bootstrap mask [..., B]."""
        o = self.objective
        x = jnp.stack([o.policy_input(b.obs, b.z, b.t - 1), o.policy_input(b.next_obs, b.z, b.t)], -3)
        return x, o.bootstrap_mask(b)

    def _update(self, carry, xs):
        """One gradient step of SAC and of the objective on one sampled batch.

        xs = (key, batch, SAC inputs, noise)."""
        sac, obj, buf = carry
        key, b, (x, mask), noise = xs
        k_sac, k_obj = jax.random.split(key, 3)[1:]
        b, mask = self._split_rows((b, mask))
        x = self._split_rows(x, axis=1)
        o = self.objective
        # r_I with the objective's networks before this step's update (recomputed at sample time)
        r, obj, m_obj = o.reward_and_update(obj, b, k_obj)
        r = jax.lax.stop_gradient(r)
        sb = Batch(x[0], b.action, r, mask, x[1])
        sac, m_sac = self.sac.update(sac, sb, k_sac, noise) if o.trains_policy else (sac, {})
        return (sac, obj, buf), {**m_sac, **m_obj, "reward_intrinsic": jnp.mean(r)}

    def _floats_per_update(self, buf) -> int:
        """Floats one update's presampled batch takes: its rows, SAC's inputs, its noise."""
        row = sum(x.size // x.shape[0] for x in jax.tree.leaves(buf.data))
        per_row = row + 2 * self.objective.policy_input_size + 2 * self.sac.action_size + 1
        return self.cfg.batch_size * per_row

    def _update_block(self, buf) -> int:
        """Updates whose batches are drawn at once: U if all fit in `Tuning.presample_floats`,
        else the largest divisor of U that fits (at least 1)."""
        U, f = self.updates_per_iter, self._floats_per_update(buf)
        return max([d for d in range(1, U + 1) if U % d == 0 and d * f <= self.tuning.presample_floats] or [1])

    def interleave_problems(self) -> list:
        """Why `--schedule interleave` can't run here (empty: it can), each with the numbers
        involved: an env that steps in substeps, at least one update per substep besides the
        first, and the iteration's batches drawn at once."""
        S, U = self.venv.n_substeps, self.updates_per_iter
        out = []
        if S < 1:
            out.append(f"{self.cfg.env} ({self.cfg.backend}) has 0 physics substeps (it must step in substeps: "
                       "brax envs that pass the action straight to the physics)")
        elif U - 1 < S:
            out.append(f"its {S} physics substeps need >= {S + 1} updates per iteration (one per substep besides "
                       f"the first), here {U} (num_envs x utd = {self.cfg.num_envs} x {self.cfg.utd:g})")
        buf = jax.eval_shape(self._init, jax.random.PRNGKey(0)).buffer
        if self._update_block(buf) != U:
            out.append(f"the iteration's {U} batches must be drawn at once, and they take more than the "
                       f"{self.tuning.presample_floats:,}-float limit (a smaller --batch-size or fewer updates "
                       "per iteration)")
        return out

    def interleave_per_substep(self) -> int:
        """k: updates beside each physics substep under `--schedule interleave` (the rest run after)."""
        return min((self.updates_per_iter - 1) // max(self.venv.n_substeps, 1), self.tuning.interleave_max)

    def _updates(self, carry, key, phys=None):
        """The iteration's U updates. The batches, SAC's inputs and its noise are drawn for all U
        at once (the buffer does not change during the updates; one gather, one RNG call), or, past
        `Tuning.presample_floats`, for blocks of updates (the largest divisor of U that fits). The
        metrics are those of the first update (peeled off the loop): the other U − 1 compute none
        (XLA drops their metric-only kernels), which matters on a GPU, where a small step is bound
        by its number of kernels. phys = (action, physics state): `--schedule interleave` steps
        the physics substeps beside the updates and returns the last one's state too."""
        U, B = self.updates_per_iter, self.cfg.batch_size
        k_b, k_n, k_u = jax.random.split(key, 3)
        keys = jax.random.split(k_u, U)
        buf = carry[2]
        blk = self._update_block(buf)

        def drawn(kb, kn, ks, n):
            b = replay.sample(buf, kb, (n, B))
            return (ks, b, self._inputs(b), jax.random.normal(kn, (n, 2 * B, self.sac.action_size)))

        step = lambda c, x: (self._update(c, x)[0], None)
        loop = lambda c, xs: jax.lax.scan(step, c, xs, unroll=self.update_unroll)[0]
        if blk == U:
            xs = drawn(k_b, k_n, keys, U)
        else:  # blocks: the first drawn here, the others inside the loop over blocks
            nb = U // blk
            kbs, kns = jax.random.split(k_b, nb), jax.random.split(k_n, nb)
            kus = keys.reshape((nb, blk) + keys.shape[1:])
            xs = drawn(kbs[0], kns[0], kus[0], blk)
        carry, m = self._update(carry, jax.tree.map(lambda v: v[0], xs))
        if phys is not None:
            carry, phys = self._updates_beside_substeps(carry, xs, phys, loop)
            return carry, m, phys
        if blk > 1:
            carry = loop(carry, jax.tree.map(lambda v: v[1:], xs))
        if blk < U:
            rest = (kbs[1:], kns[1:], kus[1:])
            carry = jax.lax.scan(lambda c, k: (loop(c, drawn(*k, blk)), None), carry, rest)[0]
        return carry, m

    def _updates_beside_substeps(self, carry, xs, phys, loop):
        """Updates 2..U of `xs` with the env's S physics substeps: S trips of k updates and one
        substep (independent chains of kernels, which a GPU may run side by side), then the
        updates left over, in the usual loop."""
        (act, p), S, U = phys, self.venv.n_substeps, self.updates_per_iter
        k = self.interleave_per_substep()
        part = jax.tree.map(lambda v: v[1:1 + S * k].reshape((S, k) + v.shape[1:]), xs)

        def trip(c, x):
            c_upd, q = c
            for j in range(k):
                c_upd = self._update(c_upd, jax.tree.map(lambda v: v[j], x))[0]
            return (c_upd, self.venv.substep(q, act)), None

        (carry, p), _ = jax.lax.scan(trip, (carry, p), part)
        if 1 + S * k < U:
            carry = loop(carry, jax.tree.map(lambda v: v[1 + S * k:], xs))
        return carry, p

    def _scheduled_updates(self, carry, key, it):
        """`_updates`, or, with fewer than one update per iteration, on every update_every-th
        iteration only (zero metrics on the others); also whether they ran."""
        if self.update_every == 1:
            return (*self._updates(carry, key), jnp.asarray(True))
        run = it % self.update_every == 0
        m_shape = jax.eval_shape(self._updates, carry, key)[1]
        skip = lambda c, k: (c, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), m_shape))
        return (*jax.lax.cond(run, self._updates, skip, carry, key), run)

    # --- one iteration: filling the buffer, then training ---------------------------------
    def _fill_iteration(self, ts: TrainState):
        """An iteration before min_replay: act, env step, option bookkeeping, insert."""
        key, k_env, _ = jax.random.split(ts.key, 3)  # as a training iteration splits it
        env, opt, tr, _ = self._env_step(ts, k_env)
        buf, obj = self._insert(ts.buffer, ts.obj, tr)
        return TrainState(ts.sac, obj, env, opt, buf, key, ts.iteration + 1), all_finite(tr)

    def _iteration(self, ts: TrainState):
        """A training iteration, its parts ordered by the schedule; (state, (update metrics,
        per-iteration sums))."""
        key, k_env, k_upd = jax.random.split(ts.key, 3)
        it = ts.iteration + 1
        if self.schedule == "serial":
            env, opt, tr, out = self._env_step(ts, k_env)
            buf, obj = self._insert(ts.buffer, ts.obj, tr)
            (sac, obj, buf), m, updated = self._scheduled_updates((ts.sac, obj, buf), k_upd, it)
        elif self.schedule == "overlap":  # the updates sample the buffer before this step's rows
            (sac, obj, buf), m, updated = self._scheduled_updates((ts.sac, ts.obj, ts.buffer), k_upd, it)
            env, opt, tr, out = self._env_step(ts, k_env)
            buf, obj = self._insert(buf, obj, tr)
        else:  # interleave: overlap's order, the env's physics substeps inside the update loop
            a, k_step, k_z = self._act(ts, k_env)
            act = a[..., :self.act_size]
            carry = (ts.sac, ts.obj, ts.buffer)
            (sac, obj, buf), m, phys = self._updates(carry, k_upd, (act, self.venv.step_begin(ts.env, act)))
            updated = jnp.asarray(True)  # it needs >= 1 update per substep, so one every iteration
            env, out = self.venv.step_end(ts.env, act, phys, k_step)
            env, opt, tr, out = self._options_after(ts, a, env, out, k_z)
            buf, obj = self._insert(buf, obj, tr)
        done = out.done.astype(jnp.float32)
        stats = {"updated": updated.astype(jnp.float32), "episodes": jnp.sum(done),
                 "ep_return_sum": jnp.sum(done * out.ep_return),
                 "ep_length_sum": jnp.sum(done * out.ep_length),
                 "x_speed_sum": jnp.sum(jnp.abs(out.x_vel)),  # how much the options move
                 **option_end_sums(tr, out.done),
                 "rows_finite": all_finite(tr),  # a NaN state must not pass into the buffer unseen
                 **self.objective.step_stats(ts.obj, tr)}
        return TrainState(sac, obj, env, opt, buf, key, it), (m, stats)

    # --- the compiled programs --------------------------------------------------------------
    def _fill(self, ts: TrainState):
        """`fill_iters` iterations without updates, from an empty buffer to min_replay rows
        (as brax's SAC prefills its buffer); returns the state and whether every row is finite."""
        ts, finite = jax.lax.scan(lambda c, _: self._fill_iteration(c), ts, None, self.fill_iters)
        return ts, jnp.all(finite)

    def _chunk(self, ts: TrainState):
        """`iters_per_chunk` training iterations; returns the state and the interval's metrics."""
        ts, (m, s) = jax.lax.scan(lambda c, _: self._iteration(c), ts, None, self.iters_per_chunk)
        w = s["updated"]
        nw = jnp.maximum(jnp.sum(w), 1.0)
        out = {k: jnp.sum(v * w) / nw for k, v in m.items()}
        ne = jnp.sum(s["episodes"])
        out["ep_return"] = jnp.where(ne > 0, jnp.sum(s["ep_return_sum"]) / jnp.maximum(ne, 1), jnp.nan)
        out["ep_length"] = jnp.where(ne > 0, jnp.sum(s["ep_length_sum"]) / jnp.maximum(ne, 1), jnp.nan)
        out["x_speed"] = jnp.sum(s["x_speed_sum"]) / (self.iters_per_chunk * self.cfg.num_envs)
        out["mean_option_length"] = mean_option_length({k: jnp.sum(s[k]) for k in ("option_ends", "option_length_sum")})
        out["updates"] = jnp.sum(w) * self.updates_per_iter
        out.update(self.objective.interval_metrics(ts.obj, {k: jnp.sum(v) for k, v in s.items()}))
        ts = ts.replace(obj=self.objective.curriculum_step(ts.obj, out))
        # the networks, the losses and the rows this interval stored (env observations, rewards)
        out["finite"] = all_finite((ts.sac, ts.obj)) & jnp.all(s["rows_finite"]) & jnp.all(
            jnp.array([jnp.isfinite(v) for k, v in m.items()]))
        return ts, out

    # --- evaluation -------------------------------------------------------------------------
    def evaluate(self, ts: TrainState, key=None, episodes: int | None = None, metrics=None):
        """Deterministic rollout of every option for one episode (vmapped); numbers per option.
        final_pos [K, 2] and pos [K, T, 2] are the first episode's; final_pos is each option's
        last valid position (the terminal state's where the episode terminated).
        metrics: the caller's own evaluation metrics, `metrics(env, rollout) -> dict` of arrays,
        computed inside the same compiled call (e.g. `analysis.coverage.position_metrics`);
        rollout is `rollout_options`' dict over all options and episodes."""
        episodes = episodes or self.cfg.eval_episodes
        key = jax.random.PRNGKey(self.cfg.seed + 1) if key is None else key
        return self._eval_fn(ts.sac.policy, episodes, ts.obj, key, metrics)

    @cached_property
    def _eval_fn(self):
        return jax.jit(self._evaluate, static_argnums=(1, 4))

    def eval_states(self, key, n: int):
        """The n initial EnvStates (batched) that `rollout_options(…, key, …)` starts from: drawn
        from the first half of `split(key)` as `VecEnv.reset` draws them."""
        return reset_batch(self.venv.env, jax.random.split(key)[0], n)

    def option_actor(self, policy, obj_state, z):
        """`envs.rollout.rollout`'s act for the deterministic policy holding options z [n]; the
        carry is each env's time into its option (start it at zeros(n) int32): where the option
        ends by itself (a fixed length, a learned stop) the held option starts afresh, t = 0, as in
        training (no objective's own end reads s_{t+1}, which the actor does not see). info:
        option_t, that time when acting."""
        obj = self.objective

        def act(s, t, _):
            a = self.sac.act(policy, obj.policy_input(s.obs, z, t), None, deterministic=True)
            ends = obj.option_ends(obj_state, OptionState(z, s.obs, t + 1, ()), None, a)
            return a[..., :self.act_size], jnp.where(ends, 0, t + 1), {"option_t": t}

        return act

    def rollout_options(self, policy, obj_state, key, z, record_inner=False):
        """Roll out options `z` [n] with the deterministic policy for one episode, z held fixed,
        on the base env from `eval_states(key, n)` (no auto-reset: after a termination the
        physics goes on, masked by `valid`).

        Returns obs [n,T,obs], pos [n,T,2], x_vel [n,T] (of s_1..s_T), reward [n,T], valid [n,T]
        (no termination before step t), option_t [n,T] (steps into the current option when
        acting; it restarts from 0 where the option ends by itself) and, if `record_inner`, the
        env's inner states s_1..s_T (inner)."""
        n = z.shape[0]

        def record(s):
            rec = {"obs": s.obs, "pos": s.pos, "x_vel": s.x_vel}
            return {**rec, "inner": s.inner} if record_inner else rec

        rec, _ = rollout(self.venv.env, self.eval_states(key, n), self.option_actor(policy, obj_state, z),
                         record, steps=self.venv.episode_length, carry=jnp.zeros(n, jnp.int32))
        return rec

    def _evaluate(self, policy, episodes, obj_state, key, metrics=None):
        K = self.objective.num_options
        z = self.objective.eval_skills(episodes)
        r = self.rollout_options(policy, obj_state, key, z)
        valid = r["valid"]
        ret = jnp.sum(r["reward"] * valid, 1)
        acc = self.objective.eval_accuracy(obj_state, r["obs"], z, valid)
        length = jnp.sum(valid, 1)
        vel = jnp.sum(r["x_vel"] * valid, 1) / jnp.maximum(length, 1)
        per = lambda v: v.reshape(episodes, K).mean(0)
        extra = {} if metrics is None else metrics(self.venv.env, r)
        return {**extra, "return": per(ret), "disc_acc": per(acc), "length": per(length.astype(jnp.float32)),
                "x_velocity": per(vel), "final_pos": last_valid(r["pos"][:K], valid[:K]), "pos": r["pos"][:K]}


def all_finite(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
              if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)]
    return jnp.all(jnp.array(leaves)) if leaves else jnp.array(True)
