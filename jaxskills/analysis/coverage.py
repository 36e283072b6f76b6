"""x-y skill traces: numpy/matplotlib helpers for after an evaluation (the coverage metrics
themselves: `jaxskills.envs.coverage`)."""
from __future__ import annotations

import numpy as np


def skill_traces(pos, skill, num_skills=None, start=None, done=None):
    """Per-skill x-y traces for plotting.

    pos: [T, n, 2] positions s_1..s_T of n rollouts (time-major, e.g. `StepOut.pos` stacked by
    a scan); skill: [n] int skill of each rollout; start: optional [n, 2] s_0, prepended;
    done: optional [T, n] bool, steps after a rollout's first done become NaN (matplotlib
    leaves gaps). Returns a list, index = skill, of float arrays [k, T(+1), 2].
    """
    pos = np.asarray(pos, np.float64).copy()
    skill = np.asarray(skill).reshape(-1)
    if done is not None:
        d = np.asarray(done, bool)
        after = np.cumsum(d, axis=0) - d > 0  # strictly after the first done
        pos[after] = np.nan
    if start is not None:
        pos = np.concatenate([np.asarray(start, np.float64)[None], pos], 0)
    pos = pos.transpose(1, 0, 2)  # [n, T, 2]
    k = int(num_skills if num_skills is not None else skill.max() + 1)
    return [pos[skill == z] for z in range(k)]


def _draw_layout(ax, layout):
    walls = getattr(layout, "walls", None)
    segs = getattr(layout, "segments", layout if walls is None else None)
    if walls is not None:  # grid world: boolean [H, W], wall cells as unit squares
        w = np.asarray(walls)
        ax.imshow(w, origin="lower", cmap="Greys", vmin=0, vmax=1.3, interpolation="nearest",
                  extent=(-0.5, w.shape[1] - 0.5, -0.5, w.shape[0] - 0.5))
    else:  # point maze: [S, 2, 2] segments
        for (x0, y0), (x1, y1) in np.asarray(segs):
            ax.plot([x0, x1], [y0, y1], color="k", lw=2)


def plot_traces(traces, layout=None, path=None, ax=None, title=None, colors=None):
    """Plot skill traces (from `skill_traces`), one colour per skill, over the maze walls.

    layout: an env with `.segments` (point maze) or `.walls` (grid world), or the array
    itself. colors: one colour per skill (e.g. `plots.direction_colors` of skill vectors; then
    no legend: the colours say the skill), else a qualitative colour map. Saves to `path` if
    given; returns the figure.
    """
    import matplotlib.pyplot as plt

    fig, ax = (plt.subplots(figsize=(5, 5)) if ax is None else (ax.figure, ax))
    if layout is not None:
        _draw_layout(ax, layout)
    if colors is None:
        cmap = plt.get_cmap("tab10" if len(traces) <= 10 else "tab20" if len(traces) <= 20
                            else "viridis", max(len(traces), 1))
        colour, legend = cmap, 0 < len(traces) <= 10
    else:
        colour, legend = (lambda z: colors[z]), False
    for z, tr in enumerate(traces):
        for i, t in enumerate(np.asarray(tr)):
            ax.plot(t[:, 0], t[:, 1], color=colour(z), alpha=0.6 if colors is None else 0.9, lw=1.2,
                    label=f"skill {z}" if i == 0 and legend else None)
            end = t[~np.isnan(t[:, 0])][-1:]  # final valid position
            ax.plot(end[:, 0], end[:, 1], "o", color=colour(z), ms=3)
    ax.set_aspect("equal")
    if title:
        ax.set_title(title)
    if legend:
        ax.legend(fontsize=6, loc="upper right")
    if path is not None:
        fig.savefig(path, dpi=120, bbox_inches="tight")
    return fig
