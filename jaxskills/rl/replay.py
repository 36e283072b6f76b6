"""Ring buffer of PyTrees in device memory: O(rows) insert at a ring index, uniform sampling.

No whole-buffer `jnp.roll` on insert (brax's and QDax's queues do that once full).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class ReplayState:
    data: object  # PyTree of arrays [capacity, ...]
    pos: jax.Array  # [] int32 next row to write
    size: jax.Array  # [] int32 rows written so far (<= capacity)

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def init(example_row, capacity: int) -> ReplayState:
    """Zeroed buffer whose rows look like `example_row` (a PyTree of unbatched arrays)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example_row)
    return ReplayState(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def insert(buf: ReplayState, rows) -> ReplayState:
    """Write a batch of rows (leading dim n <= capacity) at the ring index.

    When the capacity is a multiple of n (the trainer rounds it so) every insert is one
    contiguous `dynamic_update_slice`, done in place on a donated buffer, also under vmap over
    seeds; otherwise a scatter at (pos + arange(n)) % capacity."""
    n = jax.tree.leaves(rows)[0].shape[0]
    cap = buf.capacity
    if n > cap:
        raise ValueError(f"insert of {n} rows into a buffer of {cap}")
    if cap % n == 0:
        put = lambda d, r: jax.lax.dynamic_update_slice_in_dim(d, r.astype(d.dtype), buf.pos, 0)
    else:
        idx = (buf.pos + jnp.arange(n)) % cap
        put = lambda d, r: d.at[idx].set(r.astype(d.dtype))
    data = jax.tree.map(put, buf.data, rows)
    return ReplayState(data, (buf.pos + n) % cap, jnp.minimum(buf.size + n, cap))


def insert_masked(buf: ReplayState, rows, mask) -> ReplayState:
    """Write only the rows where `mask` [n] (n <= capacity), packed at the ring index."""
    cap = buf.capacity
    m = mask.astype(jnp.int32)
    k = jnp.sum(m)
    idx = jnp.where(mask, (buf.pos + jnp.cumsum(m) - 1) % cap, cap)  # cap: out of range, dropped
    data = jax.tree.map(lambda d, r: d.at[idx].set(r.astype(d.dtype), mode="drop"), buf.data, rows)
    return ReplayState(data, (buf.pos + k) % cap, jnp.minimum(buf.size + k, cap))


def sample(buf: ReplayState, key: jax.Array, batch_size: int):
    """Uniform sample of `batch_size` written rows (with replacement)."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree.map(lambda d: d[idx], buf.data)
