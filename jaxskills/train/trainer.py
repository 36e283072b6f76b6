"""The one fused trainer shared by every objective.

One training iteration (all inside `lax.scan`, one compiled call per logging interval):

    policy(obs ⊕ Ω) → vmapped env.step → option bookkeeping (end? new Ω from the prior)
    → Transition (true s_{t+1}) → ring-buffer insert
    → U × [sample → r_I = objective.reward → SAC update → objective.update]

With `--overlap` the U updates sample the buffer as it was before this step's insert (the freshest
num_envs rows join one iteration later), so they do not wait for the env step and the two may run
side by side on a GPU; the acting policy is the same (the parameters before this iteration's updates).
`--interleave` then runs the env's physics substeps inside the update loop (`_updates`' trips).
"""
from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxskills.envs import make_env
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
    iteration: jax.Array  # [] int32 training iterations done (env steps = iteration * num_envs)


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

    def __init__(self, cfg: Config):
        validate(cfg)
        self.cfg = cfg
        self.venv = make_env(cfg.env, cfg.backend, cfg.episode_length, cfg.num_envs)
        self.obs_size = self.venv.observation_size
        self.act_size = self.venv.action_size
        self.objective = make_objective(cfg, self.obs_size)
        sc = SACConfig(tuple(cfg.hidden), cfg.lr, cfg.gamma, cfg.tau, cfg.alpha, cfg.auto_alpha)
        # the policy may output more than the env's actions (a learned stop decision)
        self.sac = SAC(sc, self.objective.policy_input_size, self.act_size + self.objective.extra_action_size,
                       one_pass=None if cfg.sac_pass == "auto" else cfg.sac_pass == "one")
        u = cfg.updates_per_iter
        self.updates_per_iter = int(round(u)) if u >= 1 else 1
        self.update_every = 1 if u >= 1 else int(round(1 / u))
        self.iters_per_chunk = max(1, cfg.log_every // cfg.num_envs)
        total_iters = -(-cfg.total_steps // cfg.num_envs)
        self.num_chunks = -(-total_iters // self.iters_per_chunk)
        self.chunk = jax.jit(self._chunk, donate_argnums=0)
        self.iterate = jax.jit(self._iteration, donate_argnums=0)  # unfused (benchmarks)
        self._eval_envs = {cfg.num_envs: self.venv}
        # a multiple of num_envs, so every insert is one contiguous in-place slice
        self.buffer_capacity = max(cfg.num_envs, cfg.buffer_size // cfg.num_envs * cfg.num_envs)
        # rows before the first update: min_replay, or all the buffer holds if rounding made it smaller
        self.min_rows = min(cfg.min_replay, self.buffer_capacity)
        self.mesh = data_mesh(cfg.devices)
        # updates per trip of the update loop: 2 on a GPU (+5 % at the peer config on an H100, batch
        # 11: adjacent updates' independent kernels overlap in one CUDA graph; 4 gave no more); 1 on the CPU
        self.update_unroll = 1 if jax.default_backend() == "cpu" else 2
        # the training loop runs the logging intervals wholly past min_replay with a second compiled
        # chunk that has no readiness `lax.cond` (which makes the host read a predicate each
        # iteration on a GPU; `ready_from_chunk`, `train_chunk_fn(ready=True)`): on a GPU (+10.7 % at the 1-env
        # MountainCar setting, docs/PERFORMANCE.md batch 15); not on the CPU (−6 % at halfcheetah, +20 % at
        # mountain_car, and a second compile: PERFORMANCE §5)
        self.ready_switch = jax.default_backend() != "cpu"
        # --interleave (with --overlap): run the env's physics substeps inside the update loop, a
        # substep beside every k = min((U − 1) // n_substeps, interleave_max) updates (one CUDA graph
        # per trip, where CONCURRENT may run them side by side; the other updates run after, in the
        # usual loop); same numbers as stepping the env first. The k updates of a trip are unrolled:
        # uncapped, 2048 envs (512 updates, spring's 16 substeps) put 31 in a trip and compiled in 121 s
        # (H100, docs/PERFORMANCE.md session 10); 256 envs have 3
        self.interleave_env = False
        self.interleave_max = 4
        self.presample_floats = 2**26  # an iteration's batches (+ SAC inputs, noise) drawn at once up to 256 MB
        # with SAC's one pass (--sac-pass one): a DIAYN-style discriminator joins its critic ensemble
        self.join_disc = True
        self.set_flat_params(resolve_auto(cfg).flat_params)
        if cfg.interleave is None:  # auto (the `fast` preset): where it can run, on one GPU (no mesh:
            # --devices 1, or 0 where there is one local device)
            self.interleave_env = (jax.default_backend() != "cpu" and self.mesh is None
                                   and self.interleave_ok())
        elif cfg.interleave:
            why = self.interleave_problems()
            if why:
                raise ValueError("--interleave can't run here: " + "; ".join(why))
            self.interleave_env = True

    def set_flat_params(self, on: bool):
        """Store SAC's networks and the discriminator each as one parameter vector (`FlatLayout`:
        one Adam kernel per network); call before `init`. Same numbers as the per-leaf layout."""
        self.sac.flat = on
        disc = getattr(self.objective, "disc", None)
        if disc is not None:
            disc.flat = on

    def set_bias_in_dot(self, on: bool):
        """Each layer's bias inside its matmul (`networks.dot_with_bias`) in SAC's policy and twin
        critic and an MLP discriminator: on a GPU, meant to make a layer one kernel instead of a gemm and
        a bias add. Same parameters, same numbers up to rounding; call before compiling. An A/B knob
        (`benchmarks ... --bias-in-dot`), off by default until measured on a GPU."""
        self.sac.set_bias_in_dot(on)
        disc = getattr(self.objective, "disc", None)
        if disc is not None:
            disc.set_bias_in_dot(on)

    def set_split_matmuls(self, on: bool):
        """The twin critic's first layer and the policy's output layer as two matmuls each
        (`SAC.set_split_matmuls`): on a GPU, meant to take two concatenations (the critic's [s, a],
        the policy's [∂mean, ∂log-std]) off the actor's critical path. Same parameters and numbers
        up to rounding; call before compiling. An A/B knob (`benchmarks ... --split-matmuls`), off
        by default until measured on a GPU."""
        self.sac.set_split_matmuls(on)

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
        # everything per seed but the counter: `ready`/`update_every` conds stay real conds
        axes = jax.tree.map(lambda _: 0, ts)
        # ...and the ring index: all seeds insert alike, so the insert stays an in-place slice
        buf = axes.buffer.replace(pos=None, size=None)
        return axes.replace(iteration=None, buffer=buf)

    def chunk_seeds(self, ts: TrainState):
        """`chunk` for all seeds at once; metrics get a leading seed axis."""
        return self.seeds_chunk_fn()(ts)

    def seeds_chunk_fn(self):
        """The jitted (donating) `chunk` vmapped over a leading seed axis."""
        if not hasattr(self, "_chunk_seeds"):
            self._chunk_seeds = self._jit_seeds(self._chunk)
        return self._chunk_seeds

    def _jit_seeds(self, chunk):
        axes = self._seed_axes(jax.eval_shape(self._init, jax.random.PRNGKey(0)))
        return jax.jit(jax.vmap(chunk, in_axes=(axes,), out_axes=(axes, 0)), donate_argnums=0)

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
        return jax.eval_shape(self.init_seeds, self.seeds)

    def train_chunk_fn(self, ready: bool = False):
        """The jitted chunk for `init_state()`'s layout (stacked seeds, or sharded over devices).
        ready: the variant without the per-iteration readiness cond, valid for the chunks from
        `ready_from_chunk()` on (its own function: jit's trace cache keys on the function)."""
        if ready:
            if not hasattr(self, "_chunk_ready"):
                self._chunk_ready = self._jit_layout(partial(self._chunk, static_ready=True))
            return self._chunk_ready
        if self.cfg.num_seeds > 1:
            return self.seeds_chunk_fn()
        if self.mesh is None:
            return self.chunk
        if not hasattr(self, "_chunk_sharded"):
            self._chunk_sharded = self._jit_layout(self._chunk)
        return self._chunk_sharded

    def _jit_layout(self, chunk):
        if self.cfg.num_seeds > 1:
            return self._jit_seeds(chunk)
        if self.mesh is None:
            return jax.jit(chunk, donate_argnums=0)
        from jax.sharding import NamedSharding, PartitionSpec as P

        sh = self.shardings(self.state_template())
        return jax.jit(chunk, donate_argnums=0, in_shardings=(sh,), out_shardings=(sh, NamedSharding(self.mesh, P())))

    def ready_from_chunk(self, filled_from: int = 0) -> int | None:
        """The first chunk whose every iteration is past min_replay (and updates: update_every
        1), from which the loop may run `train_chunk_fn(ready=True)`; None if `ready_switch` is
        off or some iterations skip their updates anyway. filled_from: the chunk at which the
        buffer was empty (a resume from a checkpoint without it, `--no-checkpoint-buffer`)."""
        if not self.ready_switch or self.update_every != 1:
            return None
        # chunk c's first iteration is c·I + 1 (ts.iteration counts from 0)
        first_ready_iter = -(-self.min_rows // self.cfg.num_envs) + int(self.cfg.overlap)
        return filled_from + max(0, -(-(first_ready_iter - 1) // self.iters_per_chunk))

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

    # --- acting in the env ---------------------------------------------------------------
    def _env_step(self, ts: TrainState, key, explore=True):
        """One vmapped env step with option bookkeeping; returns (new env, new opt, Transition)."""
        a, k_env, k_z = self._act(ts, key, explore)
        env, out = self.venv.step(ts.env, a[..., :self.act_size], k_env)
        return self._after_env_step(ts, a, env, out, k_z)

    def _act(self, ts: TrainState, key, explore=True):
        """The policy's action on the current obs ⊕ Ω (uniform for the first random_steps)."""
        o = ts.opt
        k_act, k_env, k_z, k_rand = jax.random.split(key, 4)
        x = self.objective.policy_input(ts.env.env.obs, o.z, o.t)
        a = self.sac.act(ts.sac.policy, x, k_act, deterministic=not explore)
        if explore and self.cfg.random_steps > 0:
            rand = jax.random.uniform(k_rand, a.shape, minval=-1.0, maxval=1.0)
            a = jnp.where(ts.iteration * self.cfg.num_envs < self.cfg.random_steps, rand, a)
        return a, k_env, k_z

    def _after_env_step(self, ts: TrainState, a, env, out, k_z):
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
            jnp.where(new, z, o.z), sel(new, s0, o.s0), jnp.where(new, 0, t),
            jax.tree.map(partial(sel, new), jax.vmap(obj.init_memory)(s0), mem))
        return env, opt, tr, out

    # --- learning ---------------------------------------------------------------------------
    def _inputs(self, b):
        """What SAC sees of sampled rows [..., B]: x [..., 2, B, in] (obs ⊕ Ω (⊕ time left) at s,
        then at s') and the bootstrap mask [..., B]."""
        o = self.objective
        x = jnp.stack([o.policy_input(b.obs, b.z, b.t - 1), o.policy_input(b.next_obs, b.z, b.t)], -3)
        return x, o.bootstrap_mask(b)

    def _update(self, carry, xs):
        """One gradient step of SAC and of the objective on one sampled batch.

        xs = (key, batch, SAC inputs, noise); batch None: sample it here (and its inputs)."""
        sac, obj, buf = carry
        key, b, (x, mask), noise = xs
        k_s, k_sac, k_obj = jax.random.split(key, 3)
        if b is None:
            b = replay.sample(buf, k_s, self.cfg.batch_size)
            x, mask = self._inputs(b)
        b, mask = self._split_rows((b, mask))
        x = self._split_rows(x, axis=1)
        o = self.objective
        head = None
        if self.join_disc and self.sac.one_pass and o.trains_policy:
            head = o.critic_head(obj, b, self.cfg.hidden)
        if head is not None:  # the discriminator rides in SAC's one pass (same numbers, fewer kernels)
            sac, m_sac, (g, aux) = self.sac.update(sac, Batch(x[0], b.action, None, mask, x[1]), k_sac, noise, head)
            r, obj, m_obj = o.apply_critic_head(obj, b, g, aux)
        else:  # r_I with the objective's networks before this step's update (recomputed at sample time)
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
        """Updates whose batches are drawn at once: U if all fit in `presample_floats`, else the
        largest divisor of U that fits; 0 if not even one does (each update samples its own)."""
        U, f = self.updates_per_iter, self._floats_per_update(buf)
        return max([d for d in range(1, U + 1) if U % d == 0 and d * f <= self.presample_floats] or [0])

    def interleave_ok(self) -> bool:
        """Whether `interleave_env` can run: --overlap, an env that steps in substeps, at least one
        update per substep besides the first, and the iteration's batches drawn at once."""
        return not self.interleave_problems()

    def interleave_problems(self) -> list:
        """Why `interleave_env` can't run here (empty: it can), each with the numbers involved."""
        S, U = self.venv.n_substeps, self.updates_per_iter
        out = [] if self.cfg.overlap else ["needs --overlap"]
        if S < 1:
            out.append(f"{self.cfg.env} ({self.cfg.backend}) has 0 physics substeps (it must step in substeps: "
                       "brax envs that pass the action straight to the physics)")
        elif U - 1 < S:
            out.append(f"its {S} physics substeps need >= {S + 1} updates per iteration (one per substep besides "
                       f"the first), here {U} (num_envs x utd = {self.cfg.num_envs} x {self.cfg.utd:g})")
        buf = jax.eval_shape(self._init, jax.random.PRNGKey(0)).buffer
        if self._update_block(buf) != U:
            out.append(f"the iteration's {U} batches must be drawn at once, and they take more than the "
                       f"{self.presample_floats:,}-float limit (a smaller --batch-size or fewer updates per iteration)")
        return out

    def interleave_per_substep(self) -> int:
        """k: updates beside each physics substep under `interleave_env` (the rest run after)."""
        return min((self.updates_per_iter - 1) // max(self.venv.n_substeps, 1), self.interleave_max)

    def _substeps(self, phys):
        act, p = phys
        return act, jax.lax.fori_loop(0, self.venv.n_substeps, lambda i, q: self.venv.substep(q, act), p)

    def _updates(self, carry, key, phys=None):
        """The iteration's U updates. The batches, SAC's inputs and its noise are drawn for all U
        at once (the buffer does not change during the updates; one gather, one RNG call), or, past
        `presample_floats` (256 MB), for blocks of updates (the largest divisor of U that fits; per
        update if none does). The metrics are those of the first update (peeled off the scan): the
        other U − 1 compute none (XLA drops their metric-only kernels), which matters on a GPU,
        where a small step is bound by its number of kernels."""
        U, B = self.updates_per_iter, self.cfg.batch_size
        k_b, k_n, k_u = jax.random.split(key, 3)
        keys = jax.random.split(k_u, U)
        buf = carry[2]
        blk = self._update_block(buf)

        def drawn(kb, kn, ks, n):
            b = replay.sample(buf, kb, (n, B))
            return (ks, b, self._inputs(b), jax.random.normal(kn, (n, 2 * B, self.sac.action_size)))

        step = lambda c, x: (self._update(c, x)[0], None)
        scan = lambda c, xs: jax.lax.scan(step, c, xs, unroll=self.update_unroll)[0]
        if blk == 0:
            xs = (keys, None, (None, None), None)
        elif blk == U:
            xs = drawn(k_b, k_n, keys, U)
        else:  # blocks: the first drawn here, the others inside the loop over blocks
            nb = U // blk
            kbs, kns = jax.random.split(k_b, nb), jax.random.split(k_n, nb)
            kus = keys.reshape((nb, blk) + keys.shape[1:])
            xs = drawn(kbs[0], kns[0], kus[0], blk)
        first = jax.tree.map(lambda v: v[0], xs)
        carry, m = self._update(carry, first)
        if phys is not None:  # the env's physics substeps inside the update loop (`interleave_env`)
            assert blk == U, "interleave_env needs the iteration's batches drawn at once"
            (act, p), S = phys, self.venv.n_substeps
            k = self.interleave_per_substep()  # updates per substep; the rest run after, as usual
            part = jax.tree.map(lambda v: v[1:1 + S * k].reshape((S, k) + v.shape[1:]), xs)

            def trip(c, x):  # k updates and one physics substep: independent chains of kernels
                c_upd, q = c
                for j in range(k):
                    c_upd = self._update(c_upd, jax.tree.map(lambda v: v[j], x))[0]
                return (c_upd, self.venv.substep(q, act)), None

            (carry, p), _ = jax.lax.scan(trip, (carry, p), part)
            if 1 + S * k < U:
                carry = scan(carry, jax.tree.map(lambda v: v[1 + S * k:], xs))
            return carry, m, (act, p)
        if U > 1 and blk != 1:
            carry = scan(carry, jax.tree.map(lambda v: v[1:], xs))
        if 1 <= blk < U:
            rest = (kbs[1:], kns[1:], kus[1:])
            carry = jax.lax.scan(lambda c, k: (scan(c, drawn(*k, blk)), None), carry, rest)[0]
        return carry, m

    def _iteration(self, ts: TrainState, static_ready: bool = False):
        key, k_env, k_upd = jax.random.split(ts.key, 3)
        if self.interleave_env:  # the env's substeps run inside the update loop (below)
            a, k_step, k_z = self._act(ts, k_env)
            act = a[..., :self.act_size]
            phys = (act, self.venv.step_begin(ts.env, act))
        else:
            env, opt, tr, out = self._env_step(ts, k_env)
        it = ts.iteration + 1
        overlap = self.cfg.overlap
        if overlap:  # the updates see the buffer before this step's rows: independent of the env step
            buf, obj = ts.buffer, ts.obj
        else:
            buf = replay.insert(ts.buffer, tr)
            obj = self.objective.observe(ts.obj, tr)  # e.g. keep option-end rows
        # the rows the updates sample from, not iteration·num_envs: a run resumed from a checkpoint
        # without its buffer (--no-checkpoint-buffer) refills min_replay rows before updating again
        ready = (buf.size >= self.min_rows) & (it % self.update_every == 0)

        do_updates = lambda c: self._updates(c, k_upd)
        skip_carry = lambda c: c
        carry = (ts.sac, obj, buf)
        if self.interleave_env:
            assert overlap, "interleave_env needs --overlap (the updates must not wait for the env step)"

            def do_updates(c):
                c, m, ph = self._updates(c[:3], k_upd, c[3])
                return (*c, ph), m

            skip_carry = lambda c: (*c[:3], self._substeps(c[3]))
            carry = (*carry, phys)
        if static_ready:  # every iteration updates: valid only past min_replay
            assert self.update_every == 1, "static_ready needs at least one update per iteration"
            carry, m = do_updates(carry)
            ready = jnp.asarray(True)
        else:
            m_shape = jax.eval_shape(do_updates, carry)[1]
            skip = lambda c: (skip_carry(c), jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), m_shape))
            carry, m = jax.lax.cond(ready, do_updates, skip, carry)
        sac, obj, buf = carry[:3]
        if self.interleave_env:
            env, out = self.venv.step_end(ts.env, act, carry[3][1], k_step)
            env, opt, tr, out = self._after_env_step(ts, a, env, out, k_z)
        if overlap:
            buf = replay.insert(buf, tr)
            obj = self.objective.observe(obj, tr)
        done = out.done.astype(jnp.float32)
        stats = {"updated": ready.astype(jnp.float32), "episodes": jnp.sum(done),
                 "ep_return_sum": jnp.sum(done * out.ep_return),
                 "ep_length_sum": jnp.sum(done * out.ep_length),
                 **option_end_sums(tr, out.done),
                 "rows_finite": all_finite(tr),  # a NaN state must not pass into the buffer unseen
                 **self.objective.step_stats(ts.obj, tr)}
        ts = TrainState(sac, obj, env, opt, buf, key, it)
        return ts, (m, stats)

    def _chunk(self, ts: TrainState, static_ready: bool = False):
        """`iters_per_chunk` fused iterations; returns the state and the interval's metrics.
        static_ready: no readiness cond (only past min_replay, see `ready_from_chunk`)."""
        ts, (m, s) = jax.lax.scan(lambda c, _: self._iteration(c, static_ready), ts, None, self.iters_per_chunk)
        w = s["updated"]
        nw = jnp.maximum(jnp.sum(w), 1.0)
        out = {k: jnp.sum(v * w) / nw for k, v in m.items()}
        ne = jnp.sum(s["episodes"])
        out["ep_return"] = jnp.where(ne > 0, jnp.sum(s["ep_return_sum"]) / jnp.maximum(ne, 1), jnp.nan)
        out["ep_length"] = jnp.where(ne > 0, jnp.sum(s["ep_length_sum"]) / jnp.maximum(ne, 1), jnp.nan)
        out["mean_option_length"] = mean_option_length({k: jnp.sum(s[k]) for k in ("option_ends", "option_length_sum")})
        out["updates"] = jnp.sum(w) * self.updates_per_iter
        out.update(self.objective.interval_metrics(ts.obj, {k: jnp.sum(v) for k, v in s.items()}))
        ts = ts.replace(obj=self.objective.curriculum_step(ts.obj, out))
        # the networks, the losses and the rows this interval stored (env observations, rewards)
        out["finite"] = all_finite((ts.sac, ts.obj)) & jnp.all(s["rows_finite"]) & jnp.all(
            jnp.array([jnp.isfinite(v) for k, v in m.items()]))
        return ts, out

    # --- evaluation -------------------------------------------------------------------------
    def evaluate(self, ts: TrainState, key=None, episodes: int | None = None):
        """Deterministic rollout of every option for one episode (vmapped); numbers per option."""
        episodes = episodes or self.cfg.eval_episodes
        key = jax.random.PRNGKey(self.cfg.seed + 1) if key is None else key
        if not hasattr(self, "_eval_fn"):
            self._eval_fn = jax.jit(self._evaluate, static_argnums=1)
        return self._eval_fn(ts.sac.policy, episodes, ts.obj, key)

    def rollout_options(self, policy, obj_state, key, z, record_inner=False):
        """Roll out options `z` [n] with the deterministic policy for one episode, z held fixed.

        Returns obs [n,T,obs], pos [n,T,2], x_vel [n,T], reward [n,T], valid [n,T] (before the
        first termination), option_t [n,T] (steps into the current option when acting; it restarts
        from 0 where the option ends by itself) and the env's inner states if `record_inner`."""
        cfg, obj = self.cfg, self.objective
        n = z.shape[0]
        if n not in self._eval_envs:
            self._eval_envs[n] = make_env(cfg.env, cfg.backend, cfg.episode_length, n)
        venv = self._eval_envs[n]
        k_reset, key = jax.random.split(key)
        vs = venv.reset(k_reset)

        def step(carry, k):
            vs, alive, t = carry
            x = obj.policy_input(vs.env.obs, z, t)
            a = self.sac.act(policy, x, None, deterministic=True)
            vs2, out = venv.step(vs, a[..., :self.act_size], k)
            rec = {"obs": out.next_obs, "pos": out.pos, "x_vel": out.x_vel,
                   "reward": out.reward, "valid": alive, "option_t": t}
            if record_inner:
                rec["inner"] = jax.tree.map(lambda x: x, vs.env.inner)
            alive = alive & ~out.terminated
            # where the option ends by itself (a fixed length, a learned stop) the held option
            # starts afresh, t = 0, as in training
            ends = obj.option_ends(obj_state, OptionState(z, vs.env.obs, t + 1, ()), out.next_obs, a)
            return (vs2, alive, jnp.where(ends, 0, t + 1)), rec

        keys = jax.random.split(key, cfg.episode_length)
        _, rec = jax.lax.scan(step, (vs, jnp.ones(n, bool), jnp.zeros(n, jnp.int32)), keys)
        return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), rec)

    def _evaluate(self, policy, episodes, obj_state, key):
        K = self.objective.num_options
        z = jnp.tile(jnp.arange(K, dtype=jnp.int32), episodes)
        r = self.rollout_options(policy, obj_state, key, z)
        valid = r["valid"]
        ret = jnp.sum(r["reward"] * valid, 1)
        acc = self.objective.eval_accuracy(obj_state, r["obs"], z, valid)
        length = jnp.sum(valid, 1)
        vel = jnp.sum(r["x_vel"] * valid, 1) / jnp.maximum(length, 1)
        per = lambda v: v.reshape(episodes, K).mean(0)
        env, extra = self.venv.env, {}
        if env.has_position:  # LSD/METRA coverage: unique 1x1 x-y cells visited by all skills
            from jaxskills.analysis.coverage import unique_cells

            extra["coverage_cells"] = unique_cells(r["pos"], valid=valid)
            room = getattr(env, "in_start_room", lambda xy: None)(r["pos"][:, -1])
            if room is not None:  # EDL: fraction of skills that end outside the start room
                extra["frac_outside_start_room"] = jnp.mean(~room)
        return {**extra, "return": per(ret), "disc_acc": per(acc), "length": per(length.astype(jnp.float32)),
                "x_velocity": per(vel), "final_pos": r["pos"][:K, -1], "pos": r["pos"][:K]}


def all_finite(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)
              if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)]
    return jnp.all(jnp.array(leaves)) if leaves else jnp.array(True)
