"""Where a run's TrainState lives: seeds stacked on a leading axis (vmap) and envs split over
devices (jax.sharding). The step (`step.py`) is written for one seed on one device; `Layout.jit`
makes any of its programs (state → (state, out)) run on the run's layout.

- --num-seeds S > 1: S independent TrainStates stacked on a leading axis, vmapped in one
  compiled program; the iteration counter and the ring index stay shared (`seed_axes`).
- --devices D > 1: env and option states split along num_envs over a 1-D mesh ("data"),
  everything else (networks, optimisers, replay buffer, keys) replicated. In the step, each
  sampled batch is split along its rows (`split_rows`, the step's `Spec.split_rows`), so each
  device computes the losses of its rows and XLA all-reduces the gradients; the buffer stays
  replicated so the insert is one all-gather of num_envs rows and sampling needs no communication.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from jaxskills.train.step import TrainState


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


def seed_axes(ts: TrainState):
    """vmap's axes of stacked seeds: everything per seed but the counter (the `update_every` cond
    stays a real cond) and the ring index (all seeds insert alike, so the insert stays an in-place
    slice)."""
    axes = jax.tree.map(lambda _: 0, ts)
    buf = axes.buffer.replace(pos=None, size=None)
    return axes.replace(iteration=None, buffer=buf)


class Layout:
    """A run's seeds (`num_seeds` of them, from `first_seed`) and devices (`devices`: --devices).
    `init(seed)` is one seed's fresh TrainState."""

    def __init__(self, num_seeds: int, first_seed: int, num_envs: int, devices: int,
                 init: Callable[[int], TrainState]):
        self.num_seeds, self.num_envs, self.init = num_seeds, num_envs, init
        self.seeds = [first_seed + i for i in range(num_seeds)]
        self.mesh = data_mesh(devices)

    @property
    def trivial(self) -> bool:
        """One seed on one device: the step's programs run as they are."""
        return self.num_seeds == 1 and self.mesh is None

    # --- state ------------------------------------------------------------------------------
    def init_seeds(self, seeds) -> TrainState:
        """TrainStates of `seeds` stacked on a leading axis (the iteration counter shared)."""
        # one seed at a time, then stacked, not jit(vmap(init)): a vmapped init batches the orthogonal
        # initialisers' QRs (VALOR's LSTM decoder: 8 of 64×64), and on the CPU (jaxlib 0.10.2) several
        # independent batched LAPACK QRs in one program hang it forever, every thread idle (docs/RUNS.md)
        per = [self.init(int(s)) for s in seeds]  # as a lone run of seed s
        ts = jax.tree.map(lambda *x: jnp.stack(x), *per)
        buf = ts.buffer.replace(pos=ts.buffer.pos[0], size=ts.buffer.size[0])
        return ts.replace(iteration=ts.iteration[0], buffer=buf)

    def fresh(self, seed: int) -> TrainState:
        """The run's fresh state from `seed`: one seed, or seed, seed + 1, ... stacked, placed on
        the devices."""
        n = self.num_seeds
        return self.place(self.init(seed) if n == 1 else self.init_seeds([seed + i for i in range(n)]))

    def template(self):
        """Shapes and dtypes of `fresh()` (for restoring a checkpoint; nothing allocated)."""
        if self.num_seeds == 1:
            return self.one_template()
        # the seeds stay Python ints (init_seeds makes each seed's key from int(s))
        return jax.eval_shape(lambda: self.init_seeds(self.seeds))

    def one_template(self):
        """Shapes and dtypes of one seed's state."""
        return jax.eval_shape(lambda: self.init(0))

    def seed_state(self, ts: TrainState, i: int = 0) -> TrainState:
        """Seed i's own TrainState out of a stacked one (identity for a single-seed run)."""
        if self.num_seeds == 1:
            if i != 0:
                raise ValueError(f"seed index {i}: this run trained one seed (--num-seeds 1)")
            return ts
        if not 0 <= i < self.num_seeds:
            raise ValueError(f"seed index {i}: must be in [0, --num-seeds ({self.num_seeds}))")
        def pick(a, x):
            if a is None:
                return x
            if isinstance(x, jax.ShapeDtypeStruct):  # a part left as its template (a checkpoint's
                return jax.ShapeDtypeStruct(x.shape[1:], x.dtype)  # buffer saved without its rows)
            return x[i]
        return jax.tree.map(pick, seed_axes(ts), ts, is_leaf=lambda v: v is None)

    # --- the compiled programs ----------------------------------------------------------------
    def jit(self, fn):
        """fn (one seed on one device: state → (state, out)) jitted, donating its state, for this
        layout: vmapped over the stacked seeds (out gets a leading seed axis), or sharded over the
        devices."""
        if self.num_seeds > 1:
            return self.jit_seeds(fn)
        if self.mesh is None:
            return jax.jit(fn, donate_argnums=0)
        from jax.sharding import NamedSharding, PartitionSpec as P

        sh = self.shardings(self.template())
        return jax.jit(fn, donate_argnums=0, in_shardings=(sh,), out_shardings=(sh, NamedSharding(self.mesh, P())))

    def jit_seeds(self, fn):
        """fn vmapped over stacked seeds (any number of them), jitted, donating its state."""
        axes = seed_axes(self.one_template())
        return jax.jit(jax.vmap(fn, in_axes=(axes,), out_axes=(axes, 0)), donate_argnums=0)

    # --- several devices: SPMD through jax.sharding (GSPMD partitions the one compiled step) ---
    def place(self, ts: TrainState) -> TrainState:
        """ts on the devices (env and option states split along num_envs); as is on one."""
        if self.mesh is None:
            return ts
        return jax.device_put(ts, self.shardings(ts))

    def shardings(self, ts):
        from jax.sharding import NamedSharding, PartitionSpec as P

        rep, split = NamedSharding(self.mesh, P()), NamedSharding(self.mesh, P("data"))
        n = self.num_envs
        per_env = lambda x: split if getattr(x, "ndim", 0) >= 1 and x.shape[0] == n else rep
        sh = jax.tree.map(lambda _: rep, ts)
        return sh.replace(env=jax.tree.map(per_env, ts.env), opt=jax.tree.map(per_env, ts.opt))

    def split_rows(self, tree, axis: int = 0):
        """Inside the step: tree's rows (along `axis`) split over the devices; as is on one."""
        if self.mesh is None:
            return tree
        from jax.sharding import NamedSharding, PartitionSpec as P

        spec = P(*([None] * axis + ["data"]))
        return jax.lax.with_sharding_constraint(tree, NamedSharding(self.mesh, spec))
