"""Grid worlds from ASCII maps, pure JAX.

Maps: '#' wall, '.' free, 'S' start (free). Cell (x, y) = (column, rows from the *bottom*),
so "up" is +y. A continuous action a in [-1, 1]^2 picks one of 5 moves: stay if
max|a_i| < 0.5, else along the axis of the largest |a_i| (x wins ties) in its sign's
direction: +x right, -x left, +y up, -y down. A move into a wall stays put.
obs = cell scaled to [-1, 1] (2 * (x, y) / (W - 1, H - 1) - 1), or a one-hot of the cell
(`onehot=True`, index y * W + x); pos = (x, y) as float. No termination, reward 0.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxskills.envs import register
from jaxskills.envs.base import Env, EnvState, make_state

LAYOUTS = {
    "open": """
###########
#.........#
#.........#
#.........#
#.........#
#....S....#
#.........#
#.........#
#.........#
#.........#
###########""",
    # Sutton, Precup & Singh (1999); start in the lower-left room.
    "four_rooms": """
#############
#.....#.....#
#.....#.....#
#...........#
#.....#.....#
#.....#.....#
##.####.....#
#.....###.###
#.....#.....#
#.....#.....#
#...........#
#.S...#.....#
#############""",
}

# the start room of a layout: cells with x < X and y < Y
START_ROOMS = {"four_rooms": (5.5, 5.5)}  # the lower-left room (x, y in 1..5)

# stay, up, down, left, right as (dx, dy)
MOVES = np.array([[0, 0], [0, 1], [0, -1], [-1, 0], [1, 0]], np.int32)


def parse_layout(text: str):
    """ASCII map -> (walls [H, W] bool indexed [y, x] with y up, start (x, y))."""
    rows = [r for r in text.strip("\n").splitlines() if r.strip()]
    grid = np.array([list(r) for r in rows[::-1]])  # flip: row 0 = bottom
    walls = grid == "#"
    if not (walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()):
        raise ValueError("grid layout must be enclosed by walls")
    ys, xs = np.nonzero(grid == "S")
    if len(xs) != 1:
        raise ValueError("grid layout needs exactly one 'S'")
    return walls, (int(xs[0]), int(ys[0]))


def action_to_move(action):
    """Index into MOVES (0 stay, 1 up, 2 down, 3 left, 4 right) of a continuous action."""
    a = jnp.clip(action, -1.0, 1.0)
    ax = jnp.argmax(jnp.abs(a))
    pos = a[ax] > 0
    idx = jnp.where(ax == 0, jnp.where(pos, 4, 3), jnp.where(pos, 1, 2))
    return jnp.where(jnp.max(jnp.abs(a)) < 0.5, 0, idx)


class GridWorld(Env):
    action_size = 2
    default_episode_length = 50
    has_position = True
    task_reward = False

    def __init__(self, layout: str = "four_rooms", name: str | None = None, onehot: bool = False):
        self.layout = layout
        self.name = name or f"grid_{layout}"
        self.walls, self.start = parse_layout(LAYOUTS[layout])  # walls[y, x], for plotting
        self.height, self.width = self.walls.shape
        self.onehot = onehot
        self.observation_size = self.height * self.width if onehot else 2

    def in_start_room(self, xy):
        """Whether cells [..., 2] (x, y) lie in the start room (None: the layout defines none)."""
        if self.layout not in START_ROOMS:
            return None
        X, Y = START_ROOMS[self.layout]
        xy = jnp.asarray(xy)
        return (xy[..., 0] < X) & (xy[..., 1] < Y)

    def _state(self, cell, x_vel=0.0):
        if self.onehot:
            obs = jax.nn.one_hot(cell[1] * self.width + cell[0], self.observation_size)
        else:
            n = jnp.array([self.width - 1, self.height - 1], jnp.float32)
            obs = (2.0 * cell - n) / n
        return make_state(cell, obs, pos=cell.astype(jnp.float32), x_vel=x_vel)

    def reset(self, key: jax.Array) -> EnvState:
        return self._state(jnp.asarray(self.start, jnp.int32))

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        cell = state.inner
        nxt = cell + jnp.asarray(MOVES)[action_to_move(action)]
        blocked = jnp.asarray(self.walls)[nxt[1], nxt[0]]
        new = jnp.where(blocked, cell, nxt)
        return self._state(new, (new[0] - cell[0]).astype(jnp.float32))


register("grid_world", lambda backend=None: GridWorld("four_rooms", "grid_world"))
for _l in LAYOUTS:
    register(f"grid_{_l}", lambda backend=None, _l=_l: GridWorld(_l))
