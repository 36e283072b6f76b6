"""2-D point mazes with walls as line segments (EDL-style toy mazes), pure JAX.

The state and obs are the x-y position in the maze frame [0, W] x [0, H] (unit grid cells
are [i, i+1] x [j, j+1]). An action in [-1, 1]^2 is scaled by `max_step` (0.95) and its
norm clipped to `max_step`. A move that would cross a wall stops short of the first wall
it meets, `EPS` (perpendicular distance) before it, and wall ends are discs of radius `EPS`,
so no path touches or crosses a wall and corners cannot be cut. Fixed start, no termination,
reward 0 (no extrinsic reward). 50-step episodes as in EDL.

`square_bottleneck` is EDL's bottleneck maze reduced to its essential: a 10x10 square split
by a wall at y = 4.5 with a single unit gap at x in [2, 3] (EDL's gap is also off-centre);
start (5, 2), mid-width in the lower room (the start room, y < 4.5).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxskills.envs import register
from jaxskills.envs.base import Env, EnvState, make_state

EPS = 1e-3

# Inner walls as (x0, y0, x1, y1) segments; the outer box [0, W] x [0, H] is added.
LAYOUTS = {
    "square_bottleneck": dict(size=(10, 10), start=(5.0, 2.0), start_room_y=4.5,
                              walls=[(0, 4.5, 2, 4.5), (3, 4.5, 10, 4.5)]),
    "open": dict(size=(10, 10), start=(5.0, 5.0), walls=[]),
    "four_rooms": dict(size=(10, 10), start=(2.5, 2.5), start_room_xy=(5, 5),  # the lower-left room
                       walls=[(5, 0, 5, 2), (5, 3, 5, 7), (5, 8, 5, 10),
                              (0, 5, 2, 5), (3, 5, 7, 5), (8, 5, 10, 5)]),
}


def layout_segments(layout: str) -> np.ndarray:
    """[S, 2, 2] float32 wall segments (outer box first) of a layout."""
    W, H = LAYOUTS[layout]["size"]
    box = [(0, 0, W, 0), (W, 0, W, H), (W, H, 0, H), (0, H, 0, 0)]
    return np.asarray(box + list(LAYOUTS[layout]["walls"]), np.float32).reshape(-1, 2, 2)


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def resolve_move(p, d, segments, eps=EPS):
    """Fraction t in [0, 1] of the move p -> p + d that stops short of every wall.

    A wall crossed stops the move `eps` (perpendicular distance) before its line; a wall end
    is a disc of radius `eps` that the move stops on (so corners and collinear moves along a
    wall cannot slip through). Moving away from a wall is never blocked.
    """
    a, e = segments[:, 0], segments[:, 1] - segments[:, 0]  # [S, 2]
    ap = a - p
    denom = _cross(d, e)
    par = jnp.abs(denom) < 1e-12
    safe = jnp.where(par, 1.0, denom)
    t = _cross(ap, e) / safe  # along the move
    u = _cross(ap, d) / safe  # along the wall
    elen = jnp.linalg.norm(e, axis=-1)
    dist = jnp.abs(_cross(e, ap)) / elen  # perpendicular distance of p to the wall line
    hit = ~par & (t >= 0) & (u >= 0) & (u <= 1)
    t_line = jnp.where(hit, jnp.clip(t * (1 - eps / jnp.maximum(dist, 1e-12)), 0.0), jnp.inf)
    # wall ends: first entry of p + t d into the disc |x - c| < eps
    f = p - jnp.concatenate([segments[:, 0], segments[:, 1]])  # [2S, 2]
    dd = jnp.maximum(d @ d, 1e-12)
    fd = f @ d
    h2 = jnp.sum((f - (fd / dd)[:, None] * d) ** 2, -1)  # squared miss distance of the line
    t_in = (-fd - jnp.sqrt(jnp.maximum(dd * (eps**2 - h2), 0.0))) / dd
    inside = jnp.sum(f**2, -1) <= eps**2
    t_end = jnp.where(inside, jnp.where(fd < 0, 0.0, jnp.inf),
                      jnp.where((fd < 0) & (h2 < eps**2), jnp.maximum(t_in, 0.0), jnp.inf))
    return jnp.minimum(1.0, jnp.minimum(t_line.min(), t_end.min()))


class PointMaze(Env):
    observation_size = 2
    action_size = 2
    default_episode_length = 50
    has_position = True
    task_reward = False

    def __init__(self, layout: str = "square_bottleneck", name: str | None = None,
                 max_step: float = 0.95):
        self.layout = layout
        self.name = name or f"maze_{layout}"
        self.size = LAYOUTS[layout]["size"]
        self.start = np.asarray(LAYOUTS[layout]["start"], np.float32)
        self.segments = layout_segments(layout)  # for plotting and tests
        self.max_step = float(max_step)
        self.start_room_y = LAYOUTS[layout].get("start_room_y")
        self.start_room_xy = LAYOUTS[layout].get("start_room_xy")

    def in_start_room(self, xy):
        """Whether positions [..., 2] lie in the start room (None: the layout defines none)."""
        xy = jnp.asarray(xy)
        if self.start_room_y is not None:
            return xy[..., 1] < self.start_room_y
        if self.start_room_xy is not None:
            return (xy[..., 0] < self.start_room_xy[0]) & (xy[..., 1] < self.start_room_xy[1])
        return None

    def reset(self, key: jax.Array) -> EnvState:
        p = jnp.asarray(self.start)
        return make_state(p, p, pos=p)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        p = state.inner
        d = self.max_step * jnp.clip(action, -1.0, 1.0)
        n = jnp.linalg.norm(d)
        d = d * jnp.minimum(1.0, self.max_step / jnp.maximum(n, 1e-12))
        q = p + resolve_move(p, d, jnp.asarray(self.segments)) * d
        return make_state(q, q, pos=q, x_vel=q[0] - p[0])


register("point_maze", lambda backend=None: PointMaze("square_bottleneck", "point_maze"))
for _l in LAYOUTS:
    register(f"maze_{_l}", lambda backend=None, _l=_l: PointMaze(_l))
