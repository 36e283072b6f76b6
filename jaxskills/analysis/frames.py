"""RGB frames of skills for every env: MuJoCo offscreen for brax envs, matplotlib otherwise.

`skill_frames(env, rec, k, idx, ...)` returns uint8 [len(idx), H, W, 3] for skill k of a
`Roller` record, so the paper's figures (`render.skill_rows_figure`, `render.final_pose_grid`)
and GIFs work the same way for a maze, a grid world, MountainCar and HalfCheetah.

Renderer-less envs are drawn with matplotlib (Agg, one reused figure per drawer):
point mazes (`env.segments`) and grid worlds (`env.walls`) as the layout, the path so far and
the agent as a dot; MountainCar as its hill, the car and its velocity; anything else as the x-y
path of `pos`.
"""
from __future__ import annotations

import numpy as np


def frame_indices(n_valid: int, n: int) -> np.ndarray:
    """`n` state indices spread evenly over states 0..n_valid-1 (fewer if the episode is short)."""
    return np.unique(np.linspace(0, max(n_valid - 1, 0), max(1, n)).round().astype(int))


class StateDrawer:
    """Draws a renderer-less env's state at step t of a 2-D sequence as an RGB frame."""

    def __init__(self, env, height: int = 240, width: int = 320, dpi: int = 80):
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.env, self.h, self.w = env, int(height), int(width)
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = ax = self.fig.add_axes([0.08, 0.08, 0.9, 0.84])
        ax.tick_params(labelsize=6)
        self.kind = ("car" if getattr(env, "name", "") == "mountain_car" else
                     "grid" if hasattr(env, "walls") else
                     "maze" if hasattr(env, "segments") else "xy")
        if self.kind in ("grid", "maze"):
            from jaxskills.analysis.coverage import _draw_layout

            _draw_layout(ax, env)
            if self.kind == "maze":
                seg = np.asarray(env.segments, np.float64).reshape(-1, 2)
                lo, hi = seg.min(0), seg.max(0)
            else:
                hh, ww = np.asarray(env.walls).shape
                lo, hi = np.array([-0.5, -0.5]), np.array([ww - 0.5, hh - 0.5])
            pad = 0.02 * (hi - lo)
            ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
            ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
            ax.set_aspect("equal")
        elif self.kind == "car":
            x = np.linspace(-1.2, 0.6, 200)
            ax.plot(x, self.hill(x), color="k", lw=1.5)
            ax.plot([0.45, 0.45], [self.hill(0.45), self.hill(0.45) + 0.15], color="g", lw=2)
            ax.set_xlim(-1.25, 0.65)
            ax.set_ylim(-0.1, 1.15)
            ax.set_xlabel("position", fontsize=7)
        (self.trail,) = ax.plot([], [], color="tab:blue", lw=1.2, alpha=0.7)
        (self.dot,) = ax.plot([], [], "o", color="tab:red", ms=7)
        self.arrow = None
        self.title = ax.set_title("", fontsize=8)

    @staticmethod
    def hill(x):
        return np.sin(3 * np.asarray(x)) * 0.45 + 0.55

    def draw(self, xy, t: int, title: str = "", color=None) -> np.ndarray:
        """Frame of state t of `xy` [T, 2] (positions; MountainCar: (position, velocity))."""
        xy = np.asarray(xy, np.float64)
        p = xy[t]
        if color is not None:
            self.dot.set_color(color)
            self.trail.set_color(color)
        if self.kind == "car":
            y = self.hill(p[0])
            self.dot.set_data([p[0]], [y])
            past = xy[:t + 1, 0]
            self.trail.set_data(past, self.hill(past))
            if self.arrow is not None:
                self.arrow.remove()
            self.arrow = self.ax.annotate("", (p[0] + 3.0 * p[1], y), (p[0], y),
                                          arrowprops=dict(arrowstyle="->", color="k"))
        else:
            self.dot.set_data([p[0]], [p[1]])
            self.trail.set_data(xy[:t + 1, 0], xy[:t + 1, 1])
            if self.kind == "xy" and t == 0:
                lo, hi = np.nanmin(xy, 0), np.nanmax(xy, 0)
                span = np.maximum(hi - lo, 1.0)
                self.ax.set_xlim(lo[0] - 0.1 * span[0], hi[0] + 0.1 * span[0])
                self.ax.set_ylim(lo[1] - 0.1 * span[1], hi[1] + 0.1 * span[1])
        self.title.set_text(title)
        self.canvas.draw()
        img = np.asarray(self.canvas.buffer_rgba())[..., :3]
        return np.ascontiguousarray(img[:self.h, :self.w])

    def frames(self, xy, idx, label: str = "", color=None) -> np.ndarray:
        if self.kind == "xy":  # limits from the whole path
            self.draw(xy, 0)
        return np.stack([self.draw(xy, int(t), f"{label} t={int(t)}".strip(), color) for t in idx])


def state_xy(env, rec, k: int) -> np.ndarray:
    """The 2-D sequence a `StateDrawer` draws for skill k: (position, velocity) for
    MountainCar (its obs), else `pos`."""
    if getattr(env, "name", "") == "mountain_car":
        from jaxskills.envs.obs_norm import raw_obs

        return np.asarray(raw_obs(env, rec["obs"][k]), np.float64)[:, :2]
    return np.asarray(rec["pos"][k], np.float64)


def skill_frames(env, rec, k: int, idx, height: int = 240, width: int = 320, drawer=None,
                 label: str = "") -> np.ndarray:
    """uint8 frames [len(idx), H, W, 3] of skill k's states `idx` from a `Roller` record."""
    idx = np.asarray(idx, int)
    if getattr(env, "has_renderer", False):
        from jaxskills.analysis import render

        return render.render_trajectory(env, np.asarray(rec["q"][k])[idx], height, width)
    drawer = drawer or StateDrawer(env, height, width)
    return drawer.frames(state_xy(env, rec, k), idx, label)
