"""Matplotlib (Agg) plots of training metrics, per-skill numbers and x-y traces -> PNG files."""
from __future__ import annotations

import numbers

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _numeric(v):
    return isinstance(v, numbers.Number) or (np.ndim(v) == 0 and np.issubdtype(
        np.asarray(v).dtype, np.number))


def curve_points(metrics_rows, key, x_key="env_steps"):
    """[(x, value)] of the rows that have a number, not NaN, under `key` (x: row index if absent)."""
    return [(r.get(x_key, i), float(r[key])) for i, r in enumerate(metrics_rows)
            if key in r and _numeric(r[key]) and not np.isnan(float(r[key]))]


def plot_training_curves(metrics_rows, keys=None, path="curves.png", x_key="env_steps") -> str:
    """One panel per metric key against `x_key` (row index if absent).

    `metrics_rows`: list of dicts, one per logging interval. `keys`: None = every scalar
    numeric key but `x_key`; rows lacking a key, or NaN there (ep_return, fresh_* in an interval
    where nothing ended), are skipped for that panel: the line joins the intervals that have one.
    """
    if keys is None:
        keys = [k for k in dict.fromkeys(k for r in metrics_rows for k in r)
                if k != x_key and any(_numeric(r.get(k)) for r in metrics_rows if k in r)]
    keys = list(keys)
    if not keys:
        raise ValueError("no metric keys to plot")
    n_cols = min(3, len(keys))
    n_rows = -(-len(keys) // n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(4 * n_cols, 2.8 * n_rows), squeeze=False)
    for ax, k in zip(axes.flat, keys):
        pts = curve_points(metrics_rows, k, x_key)
        title = k
        if pts:
            title = plot_curve(ax, pts, k)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel(x_key if any(x_key in r for r in metrics_rows) else "log step", fontsize=8)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)


def plot_curve(ax, pts, key):
    """One metric's [(x, y)] on `ax`, without matplotlib's offset notation (which shows float
    rounding, e.g. a uniform prior's entropy, as a "drop" of 2e-7); a constant is a flat line
    titled with its value. Returns the panel's title."""
    x, y = (np.asarray(v, np.float64) for v in zip(*pts))
    ax.ticklabel_format(axis="y", useOffset=False)
    if np.ptp(y) <= 1e-6 * max(1.0, float(np.abs(y).max())):
        v = float(np.mean(y))
        ax.plot(x, np.full_like(y, v), marker="." if len(pts) < 30 else None)
        ax.set_ylim(v - max(1.0, abs(v)) * 0.05, v + max(1.0, abs(v)) * 0.05)
        return f"{key} (constant: {v:.4g})"
    ax.plot(x, y, marker="." if len(pts) < 30 else None)
    return key


def plot_per_skill_bars(values, ylabel, path, labels=None, title=None) -> str:
    """Bar per skill. `values`: [K] or [K, E] (E episodes -> mean with std error bars)."""
    v = np.asarray(values, np.float64)
    mean = v.mean(-1) if v.ndim == 2 else v
    err = v.std(-1) if v.ndim == 2 else None
    k = np.arange(len(mean))
    fig, ax = plt.subplots(figsize=(max(4, 0.25 * len(k) + 2), 3))
    ax.bar(k, mean, yerr=err, color="tab:blue", capsize=2)
    ax.set_xticks(k, labels if labels is not None else [str(i) for i in k],
                  fontsize=7 if len(k) > 20 else 9)
    ax.set_xlabel("skill")
    ax.set_ylabel(ylabel)
    ax.axhline(0, color="k", lw=0.5)
    return _finish(fig, ax, title, path)


def plot_xy_traces(traces, path, segments=None, layout=None, extent=None, labels=None,
                   title=None, xlabel="x", ylabel="y", colors=None, wheel=None) -> str:
    """x-y traces, one colour per skill, start o / end x markers.

    `traces`: one [T, 2] array or a sequence of them. Optional walls: `segments` [S, 2, 2];
    `layout` 2-D occupancy array (nonzero = wall, row 0 at the top) over `extent`. `colors`:
    one per trace (else a qualitative map); `wheel`: skill vectors [K, D] whose direction colour
    wheel (`add_direction_wheel`) is drawn right of the plot.
    """
    if np.ndim(traces[0]) == 1:  # a single [T, 2] trace
        traces = [traces]
    fig, ax = plt.subplots(figsize=(5, 5))
    if layout is not None:
        lay = np.asarray(layout)
        ext = extent or (0, lay.shape[1], 0, lay.shape[0])
        ax.imshow(lay != 0, cmap="Greys", extent=ext, origin="upper", alpha=0.6,
                  interpolation="nearest")
    if segments is not None:
        for (x0, y0), (x1, y1) in np.asarray(segments, np.float64):
            ax.plot([x0, x1], [y0, y1], color="k", lw=2)
    cmap = plt.get_cmap("tab20" if len(traces) > 10 else "tab10")
    for i, tr in enumerate(traces):
        tr = np.asarray(tr, np.float64)
        c = cmap(i % cmap.N) if colors is None else colors[i]
        ax.plot(tr[:, 0], tr[:, 1], color=c, lw=1, label=labels[i] if labels else None)
        ax.plot(*tr[0], "o", color=c, ms=4)
        ax.plot(*tr[-1], "x", color=c, ms=6)
    if labels:
        ax.legend(fontsize=6, ncol=2)
    if layout is not None or segments is not None:  # maps: keep distances true
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if wheel is not None:
        if title:
            ax.set_title(title)
        fig.tight_layout()
        add_direction_wheel(fig, wheel, ax)
        fig.savefig(path, dpi=100, bbox_inches="tight")
        plt.close(fig)
        return str(path)
    return _finish(fig, ax, title, path)


# --- continuous skills: colour by direction (METRA's x-y figures) --------------------------------
def skill_angles(z) -> np.ndarray:
    """The angle (rad, in [0, 2π)) of each skill vector's first two components: z [K, D], D >= 2."""
    z = np.asarray(z, np.float64)
    return np.mod(np.arctan2(z[:, 1], z[:, 0]), 2 * np.pi)


def direction_colors(z) -> np.ndarray:
    """RGBA [K, 4] of skill vectors z [K, D]: hue = the angle of (z_1, z_2) on an HSV wheel
    (0 = +x, red), full saturation and value. For D = 2 that is z's direction; for D > 2 the
    direction of its projection on the first two axes."""
    from matplotlib.colors import hsv_to_rgb

    h = skill_angles(z) / (2 * np.pi)
    rgb = hsv_to_rgb(np.stack([h, np.full_like(h, 0.9), np.full_like(h, 0.85)], -1))
    return np.concatenate([rgb, np.ones((len(h), 1))], -1)


def add_direction_wheel(fig, z, anchor=None, size=1.1):
    """A small colour wheel (`size` inches) on `fig`, its top at the top of the axes `anchor`
    and just right of it (default: the figure's first axes; save with bbox_inches="tight"): each
    direction in the colour `direction_colors` paints it, the skills z [K, D] dots inside its ring."""
    box = (anchor or fig.axes[0]).get_position()
    fw, fh = fig.get_size_inches()
    w, h = size / fw, size / fh
    ax = fig.add_axes((box.x1 + 0.35 / fw, box.y1 - h, w, h), projection="polar")
    th = np.linspace(0, 2 * np.pi, 121)
    mid = (th[:-1] + th[1:]) / 2
    ax.bar(mid, 0.45, width=np.diff(th), bottom=0.55, lw=0,
           color=direction_colors(np.stack([np.cos(mid), np.sin(mid)], -1)))
    a = skill_angles(z)
    ax.plot(a, np.full_like(a, 0.42), "k.", ms=3)
    ax.set_ylim(0, 1.0)
    two = np.asarray(z).shape[1] == 2
    ax.set_xticks(np.arange(4) * np.pi / 2, ["+x", "+y", "−x", "−y"] if two else ["+z1", "+z2", "−z1", "−z2"],
                  fontsize=6)
    ax.tick_params(pad=-2)
    ax.set_yticks([])
    ax.grid(False)
    ax.spines["polar"].set_visible(False)
    return ax


def _finish(fig, ax, title, path):
    """Title, layout, write the PNG, free the figure; returns the path."""
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)


def plot_chained(x, option, valid, path, title="options chained as in training") -> str:
    """x position over time of episodes whose options change (x [n, T+1]: s_0..s_T; option [n, T],
    the option acted on at each step; valid [n, T]), one line per episode, each stretch coloured
    by its option (20 colours, repeating): where the agent goes as it switches options."""
    from matplotlib.collections import LineCollection

    x, option, valid = np.asarray(x, np.float64), np.asarray(option), np.asarray(valid, bool)
    n, T = option.shape
    cmap = plt.get_cmap("tab20")
    fig, ax = plt.subplots(figsize=(7, 3.6))
    t = np.arange(T + 1)
    for i in range(n):
        seg = np.stack([np.stack([t[:-1], x[i, :-1]], -1), np.stack([t[1:], x[i, 1:]], -1)], 1)[valid[i]]
        ax.add_collection(LineCollection(seg, colors=cmap(option[i][valid[i]] % 20), linewidths=1.2))
    ax.set_xlim(0, T)
    lo, hi = np.nanmin(x), np.nanmax(x)
    ax.set_ylim(lo - 0.05 * (hi - lo + 1e-6), hi + 0.05 * (hi - lo + 1e-6))
    ax.set_xlabel("env step")
    ax.set_ylabel("x position")
    ax.grid(alpha=0.3)
    return _finish(fig, ax, f"{title} (colour: the option)", path)


# --- curves over seeds: mean and min-max band (the study's dynamics figure, compare) -------------
def band_points(metrics_rows, key, x_key="env_steps"):
    """(x, lo, mean, hi) arrays of `key` over seeds, one point per row that has a finite value:
    a --num-seeds run's `<key>_seeds` list (NaN seeds left out), else the row's single value."""
    x, lo, mid, hi = [], [], [], []
    for i, r in enumerate(metrics_rows):
        v = r.get(f"{key}_seeds", [r.get(key)])
        v = np.asarray([float(a) for a in v if _numeric(a)], np.float64)
        v = v[np.isfinite(v)]
        if v.size:
            x.append(r.get(x_key, i))
            lo.append(v.min()), mid.append(v.mean()), hi.append(v.max())
    return tuple(np.asarray(a, np.float64) for a in (x, lo, mid, hi))


def _steps_label(v, _):
    return f"{v / 1e6:g}M" if abs(v) >= 1e6 else f"{v / 1e3:g}k" if v else "0"


def band_figure(series, panels, path, title="", x_key="env_steps"):
    """One panel per (title, keys) of `panels`; in each, one line per run of `series` ({label:
    metric rows}): the mean over seeds with a min-max band, of the first of `keys` that the run
    logs. Panels no run logs (a metric logged only as null counts as not logged) are left out;
    None (nothing written) if none is left. A run keeps its colour in every panel, and the legend
    names every run drawn, also one that is missing from the first panel (METRA logs no
    discriminator)."""
    logged = lambda rows, k: any(r.get(k) is not None for r in rows)  # noqa: E731
    panels = [(t, ks) for t, ks in panels if any(logged(rows, k) for rows in series.values() for k in ks)]
    if not panels:
        return None
    colors = {label: f"C{i % 10}" for i, label in enumerate(series)}
    drawn = set()
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 2.8), squeeze=False)
    for ax, (name, keys) in zip(axes[0], panels):
        for label, rows in series.items():
            key = next((k for k in keys if logged(rows, k)), None)
            if key is None:
                continue
            x, lo, mid, hi = band_points(rows, key, x_key)
            if x.size:
                ax.plot(x, mid, label=label, color=colors[label], lw=1.2, marker="." if x.size < 30 else None)
                ax.fill_between(x, lo, hi, color=colors[label], alpha=0.25)
                drawn.add(label)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("env steps" if x_key == "env_steps" else x_key, fontsize=8)
        ax.xaxis.set_major_formatter(plt.FuncFormatter(_steps_label))
        ax.tick_params(labelsize=7)
    axes[0][0].legend(handles=[plt.Line2D([], [], color=colors[lab], lw=1.2, label=lab)
                               for lab in series if lab in drawn], fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return str(path)


def comparison_figure(run_dir) -> str:
    """run_dir/comparison.png from run_dir/comparison.json (a finetune run's): the training return
    curves and final deterministic returns of the finetuned skill and of SAC from scratch."""
    import json
    import os

    with open(os.path.join(run_dir, "comparison.json")) as f:
        out = json.load(f)
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for name, c in (("finetune", "tab:blue"), ("scratch", "tab:orange")):
        o = out[name]
        ax.plot(o["env_steps"], [np.nan if v is None else v for v in o["train_ep_return"]], color=c,
                label=f"{name} (train episodes)")
        ax.axhline(o["final_return"], color=c, ls="--", lw=1, label=f"{name}: final deterministic")
    ax.set_xlabel("env steps")
    ax.set_ylabel("episode return")
    ax.set_title(f"skill {out['skill']} finetuned vs SAC from scratch", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = os.path.join(run_dir, "comparison.png")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
