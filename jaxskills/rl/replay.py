"""Ring buffer of PyTrees in device memory: O(rows) insert at a ring index, uniform sampling.

No whole-buffer `jnp.roll` on insert (brax's and QDax's queues do that once full).
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class ReplayState:
    data: object  # PyTree of arrays [capacity, ...] (flat layout: one float32 [capacity, D])
    pos: jax.Array  # [] int32 next row to write
    size: jax.Array  # [] int32 rows written so far (<= capacity)
    layout: Any = struct.field(pytree_node=False, default=None)  # flat: (treedef, shapes, dtypes)

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def init(example_row, capacity: int, flat: bool = False) -> ReplayState:
    """Zeroed buffer whose rows look like `example_row` (a PyTree of unbatched arrays).

    flat=True stores each row as one float32 vector (ints and bools as exact small floats), so
    an insert is one slice write and a sample one row gather, whatever the number of fields
    (on a GPU each gather is a kernel launch); `sample` returns the PyTree as given."""
    zero = jnp.zeros((), jnp.int32)
    if flat:
        leaves, treedef = jax.tree.flatten(example_row)
        shapes = tuple(tuple(jnp.shape(x)) for x in leaves)
        dtypes = tuple(jnp.asarray(x).dtype.name for x in leaves)
        width = sum(int(np.prod(sh)) for sh in shapes)
        return ReplayState(jnp.zeros((capacity, width), jnp.float32), zero, zero, (treedef, shapes, dtypes))
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example_row)
    return ReplayState(data, zero, zero)


def _pack(layout, rows):
    leaves = jax.tree.leaves(rows)
    n = leaves[0].shape[0]
    return jnp.concatenate([x.reshape(n, -1).astype(jnp.float32) for x in leaves], -1)


def _unpack(layout, flat):
    treedef, shapes, dtypes = layout
    out, i = [], 0
    for sh, dt in zip(shapes, dtypes):
        w = int(np.prod(sh))
        out.append(flat[..., i:i + w].reshape(flat.shape[:-1] + sh).astype(dt))
        i += w
    return jax.tree.unflatten(treedef, out)


def insert(buf: ReplayState, rows) -> ReplayState:
    """Write a batch of rows (leading dim n <= capacity) at the ring index.

    When the capacity is a multiple of n (the trainer rounds it so) every insert is one
    contiguous `dynamic_update_slice`, done in place on a donated buffer, also under vmap over
    seeds; otherwise a scatter at (pos + arange(n)) % capacity. The contiguous path assumes pos
    is a multiple of n, true when every insert into the buffer has n rows (the trainer's: one row
    per env, and a checkpoint resumes only with the same --num-envs): mixed with inserts of
    other sizes, it would clamp at the end instead of wrapping."""
    n = jax.tree.leaves(rows)[0].shape[0]
    if buf.layout is not None:
        rows = _pack(buf.layout, rows)
    cap = buf.capacity
    if n > cap:
        raise ValueError(f"insert of {n} rows into a buffer of {cap}")
    if cap % n == 0:
        put = lambda d, r: jax.lax.dynamic_update_slice_in_dim(d, r.astype(d.dtype), buf.pos, 0)
    else:
        idx = (buf.pos + jnp.arange(n)) % cap
        put = lambda d, r: d.at[idx].set(r.astype(d.dtype))
    data = jax.tree.map(put, buf.data, rows)
    return buf.replace(data=data, pos=(buf.pos + n) % cap, size=jnp.minimum(buf.size + n, cap))


def insert_masked(buf: ReplayState, rows, mask) -> ReplayState:
    """Write only the rows where `mask` [n] (n <= capacity), packed at the ring index."""
    if buf.layout is not None:
        rows = _pack(buf.layout, rows)
    cap = buf.capacity
    m = mask.astype(jnp.int32)
    k = jnp.sum(m)
    idx = jnp.where(mask, (buf.pos + jnp.cumsum(m) - 1) % cap, cap)  # cap: out of range, dropped
    data = jax.tree.map(lambda d, r: d.at[idx].set(r.astype(d.dtype), mode="drop"), buf.data, rows)
    return buf.replace(data=data, pos=(buf.pos + k) % cap, size=jnp.minimum(buf.size + k, cap))


def sample(buf: ReplayState, key: jax.Array, batch_size):
    """Uniform sample of `batch_size` written rows (with replacement); a shape (U, B) gives U
    batches at once (one gather: the trainer draws all of an iteration's batches together)."""
    shape = (batch_size,) if isinstance(batch_size, int) else tuple(batch_size)
    idx = jax.random.randint(key, shape, 0, jnp.maximum(buf.size, 1))
    if buf.layout is not None:
        return _unpack(buf.layout, buf.data[idx])
    return jax.tree.map(lambda d: d[idx], buf.data)
