"""Coverage metrics of an env with a position, jittable (jnp): what evaluation measures
(`position_metrics`) and what the report counts (`unique_cells`)."""
from __future__ import annotations

import jax.numpy as jnp

from jaxskills.envs.rollout import last_valid


def unique_cells(xy, cell: float = 1.0, valid=None):
    """Number of distinct `cell` x `cell` squares (floor(xy / cell)) visited.

    The LSD/METRA state-coverage metric. xy: [..., 2] (all skills, all steps); valid: optional
    bool mask of shape xy.shape[:-1] (e.g. steps before the episode ended). Jittable.
    """
    ij = jnp.floor(jnp.asarray(xy) / cell).astype(jnp.int32).reshape(-1, 2)
    v = jnp.ones(ij.shape[0], bool) if valid is None else jnp.asarray(valid, bool).reshape(-1)
    order = jnp.lexsort((ij[:, 1], ij[:, 0], ~v))  # valid rows first, then by cell
    ij, v = ij[order], v[order]
    new = jnp.concatenate([jnp.ones(1, bool), jnp.any(ij[1:] != ij[:-1], axis=-1)])
    return jnp.sum(new & v)


def unique_x_cells(xy, cell: float = 1.0, valid=None):
    """Number of distinct `cell`-long x intervals visited: METRA's coverage metric on HalfCheetah
    (x cells), where y carries no information. Same arguments as `unique_cells`."""
    x = jnp.asarray(xy)[..., :1]
    return unique_cells(jnp.concatenate([x, jnp.zeros_like(x)], axis=-1), cell, valid)


def grid_cells(xy, valid=None):
    """EDL's maze coverage: distinct unit grid cells visited, in the maze frame (cells [i, i+1))."""
    return unique_cells(xy, 1.0, valid)


def in_lower_room(xy, wall_y: float = 4.5):
    """Start room of the bottleneck maze (`maze_square_bottleneck`): y < 4.5."""
    return jnp.asarray(xy)[..., 1] < wall_y


def frac_outside_start_room(final_xy, room_fn=in_lower_room):
    """Fraction of skills whose final position [n, 2] lies outside the start room."""
    return jnp.mean(~jnp.asarray(room_fn(final_xy), bool))


def position_metrics(env, rollout) -> dict:
    """Evaluation metrics of an env with a position (`Trainer.evaluate`'s `metrics`): LSD/METRA's
    coverage, the unique 1x1 x-y cells visited by all skills (`coverage_cells`) and the unique 1-long
    x cells (`coverage_x_cells`, METRA's HalfCheetah metric), and where the env has a start room,
    EDL's fraction of skills that end (at their last valid position) outside it. rollout:
    `train.evaluate.rollout_options`' dict."""
    if not env.has_position:
        return {}
    pos, valid = rollout["pos"], rollout["valid"]
    out = {"coverage_cells": unique_cells(pos, valid=valid), "coverage_x_cells": unique_x_cells(pos, valid=valid)}
    room = getattr(env, "in_start_room", lambda xy: None)(last_valid(pos, valid))
    if room is not None:
        out["frac_outside_start_room"] = jnp.mean(~room)
    return out
