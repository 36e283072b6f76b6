"""Offscreen MuJoCo rendering of brax env states, GIFs and the paper's skill figures.

`MUJOCO_GL` defaults to `egl` (Mesa's libEGL, headless); if EGL cannot make a context the
renderer is retried with `osmesa` (needs `apt-get install libosmesa6`).
GIFs are written with Pillow; figures with matplotlib (Agg).
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402


def mj_model_of(env_or_model):
    """The MjModel behind a jaxskills BraxEnv or PlaygroundEnv, a brax System, or an MjModel itself."""
    m = env_or_model
    for attr in ("sys", "mj_model"):
        if hasattr(m, attr):
            m = getattr(m, attr)
    import mujoco

    if not isinstance(m, mujoco.MjModel):
        raise TypeError(f"no MuJoCo model in {type(env_or_model).__name__} (has_renderer=False?)")
    return m


def qpos_of(states) -> np.ndarray:
    """[T, nq] joint positions from a time-stacked brax pipeline state (or EnvState)."""
    s = getattr(states, "inner", states)
    s = getattr(s, "data", s)  # Playground: (mjx.Data, info)
    return np.asarray(s.q if hasattr(s, "q") else s.qpos)


# The paper's Fig. 1 views HalfCheetah side-on: the planar walkers (HalfCheetah, Hopper, Walker2d)
# move in the x-z plane, so a horizontal camera looking along +y shows their whole pose, with the
# torso kept in the middle of the frame as it runs (`render_trajectory` tracks it).
SIDE_ON = {"distance": 3.0, "elevation": 0.0, "azimuth": 90.0}


def tracking_camera(distance: float = SIDE_ON["distance"], elevation: float = SIDE_ON["elevation"],
                    azimuth: float = SIDE_ON["azimuth"]):
    """A free mjvCamera whose lookat `render_trajectory` moves to the torso every frame; by
    default side-on (`SIDE_ON`: looking along +y, level with the torso)."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.elevation, cam.azimuth = distance, elevation, azimuth
    return cam


def view_direction(cam) -> np.ndarray:
    """Unit vector a free mjvCamera looks along (MuJoCo's convention: azimuth about +z from +x,
    elevation above the horizontal; a negative elevation looks down)."""
    az, el = np.deg2rad(cam.azimuth), np.deg2rad(cam.elevation)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _make_renderer(model, height, width):
    """mujoco.Renderer on MUJOCO_GL's backend (egl by default), falling back to osmesa.

    The backend is set on mujoco's gl_context module here, so it works even when mujoco was
    imported (e.g. by brax) before MUJOCO_GL was set.
    """
    import importlib

    import mujoco
    from mujoco.rendering.classic import gl_context

    first = os.environ.get("MUJOCO_GL", "egl").lower() or "egl"
    errors = []
    for name in dict.fromkeys([first, "osmesa"]):
        try:
            if name in ("egl", "osmesa"):
                gl_context.GLContext = importlib.import_module(f"mujoco.{name}").GLContext
            return mujoco.Renderer(model, height, width)
        except Exception as e:  # noqa: BLE001 - try the next backend
            errors.append(f"{name}: {type(e).__name__}: {e}")
    raise RuntimeError("no offscreen GL (EGL: Mesa libegl1; OSMesa: apt-get install "
                       "libosmesa6): " + "; ".join(errors))


def render_trajectory(env, qpos_seq, height: int = 240, width: int = 320, camera=None,
                      torso_body: int = 1, track: bool = True) -> np.ndarray:
    """Render joint positions `qpos_seq` [T, nq] -> uint8 frames [T, H, W, 3].

    `env`: a BraxEnv, brax System or MjModel. `camera`: None (torso-tracking `tracking_camera()`),
    an `mjvCamera` (if `track`, FREE cameras get lookat = torso position each frame), or a
    model camera name/id. `torso_body`: MuJoCo body id of the torso (1: first after world).
    The model's size limits H, W (offwidth/offheight, 640x480 by default).
    """
    import mujoco

    model = mj_model_of(env)
    qpos_seq = np.asarray(qpos_seq, np.float64)
    if qpos_seq.ndim != 2 or qpos_seq.shape[1] != model.nq:
        raise ValueError(f"qpos_seq must be [T, {model.nq}], got {qpos_seq.shape}")
    cam = tracking_camera() if camera is None else camera
    free = isinstance(cam, mujoco.MjvCamera) and cam.type == mujoco.mjtCamera.mjCAMERA_FREE
    track = track and free
    data = mujoco.MjData(model)
    renderer = _make_renderer(model, height, width)
    frames = np.empty((len(qpos_seq), height, width, 3), np.uint8)
    try:
        for t, q in enumerate(qpos_seq):
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            if track:
                cam.lookat[:] = data.xpos[torso_body]
            renderer.update_scene(data, camera=cam)
            frames[t] = renderer.render()
    finally:
        renderer.close()
    return frames


def save_gif(frames, path, fps: int = 20) -> str:
    """Write frames [T, H, W, 3] uint8 as a looping GIF (Pillow). Returns path."""
    from PIL import Image

    frames = np.asarray(frames, np.uint8)
    imgs = [Image.fromarray(f) for f in frames]
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(round(1000 / fps)),
                 loop=0)
    return str(path)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def skill_rows_figure(frames_per_skill, path, n_cols: int = 8, labels=None, times=None) -> str:
    """The paper's Fig. 1: one row per skill, `n_cols` frames evenly spaced over its episode.

    `frames_per_skill`: sequence of [T_k, H, W, 3] arrays. `labels`: row titles (default
    'skill k'). `times`: optional per-skill step numbers of the given frames (when the frames
    are already a selection); shown over the top row, or over every cell where skills differ.
    """
    plt = _plt()
    n = len(frames_per_skill)
    labels = labels or [f"skill {k}" for k in range(n)]
    h, w = np.asarray(frames_per_skill[0]).shape[1:3]
    size = (n_cols * 1.6 * w / h, n * 1.6 + 0.3)
    fig, axes = plt.subplots(n, n_cols, figsize=size, squeeze=False)
    for k, frames in enumerate(frames_per_skill):
        frames = np.asarray(frames)
        idx = np.linspace(0, len(frames) - 1, n_cols).round().astype(int)
        steps = idx if times is None else np.asarray(times[k])[idx]
        same = times is None or all(np.array_equal(np.asarray(t), np.asarray(times[0]))
                                    for t in times)
        for j, t in enumerate(idx):
            ax = axes[k, j]
            ax.imshow(frames[t])
            ax.set_xticks([]), ax.set_yticks([])
            if j == 0:
                ax.set_ylabel(labels[k], fontsize=8)
            if k == 0 or not same:
                ax.set_title(f"t={steps[j]}", fontsize=7)
    fig.tight_layout(pad=0.2)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)


def final_pose_grid(final_frames, path, n_cols: int = 5, labels=None) -> str:
    """The supplementary figure: a grid of the skills' final poses ([K, H, W, 3] frames)."""
    plt = _plt()
    n = len(final_frames)
    labels = labels or [f"skill {k}" for k in range(n)]
    n_rows = -(-n // n_cols)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(n_cols * 2, n_rows * 1.7), squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.set_xticks([]), ax.set_yticks([])
        if i < n:
            ax.imshow(np.asarray(final_frames[i]))
            ax.set_title(labels[i], fontsize=8)
        else:
            ax.axis("off")
    fig.tight_layout(pad=0.2)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)


def draw_2d_states(xy_seq, path, segments=None, layout=None, extent=None, labels=None,
                   title=None, xlabel="x", ylabel="y") -> str:
    """2-D state traces for envs without a renderer (maze, grid world, mountain car).

    `xy_seq`: one [T, 2] array or a sequence of them (one per skill). `segments`: walls as
    [S, 2, 2] line segments; `layout`: a 2-D occupancy array (nonzero = wall) drawn over
    `extent` = (xmin, xmax, ymin, ymax) (default: one unit per cell). Either may be None
    (mountain car: xy = (position, velocity), xlabel/ylabel to say so).
    """
    from jaxskills.analysis.plots import plot_xy_traces

    return plot_xy_traces(xy_seq, path, segments=segments, layout=layout, extent=extent,
                          labels=labels, title=title, xlabel=xlabel, ylabel=ylabel)
