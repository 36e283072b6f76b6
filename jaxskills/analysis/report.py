"""`python -m jaxskills.report RUN_DIR`: what the skills of a trained run do.

Loads the newest usable checkpoint of RUN_DIR (read-only: nothing in checkpoints/ is moved),
rolls out every skill for one episode with the deterministic policy (vmapped), and writes

    RUN_DIR/report.html     self-contained page (images inlined), opens offline
    RUN_DIR/summary.json    every number of the page (per skill and totals), flags, timings
    RUN_DIR/report/         the figures (--out DIR: all three in DIR, nothing in RUN_DIR):
        skills.png          one row per skill, frames across its episode (the paper's Fig. 1)
        final_poses.png     final poses of up to --grid-skills sampled skills (supplementary fig.)
        skill_<k>.gif       an animation of skill k, for the first --gif-skills skills
        training.png        discriminator loss and accuracy over training (metrics.jsonl)
        return.png, velocity.png, accuracy.png   per-skill env return, forward velocity and
                            discriminator accuracy on the rollout
        xy.png              x-y traces (envs with a position; MountainCar: position-velocity)
        escape.png          per skill: the largest torso move any skill / a random policy makes
                            from its settled state
        chained.png         where options chain (below): x over time, coloured by option

Frames come from MuJoCo offscreen rendering for brax envs (MUJOCO_GL=egl by default) and
from matplotlib for envs without a renderer (mazes, grid worlds, MountainCar).

The skills are the objective's evaluated ones (`eval_skills`): every integer skill 0..K−1, or for
a continuous skill space (--skills continuous) its K fixed unit vectors (for D = 2 the 8 compass
directions first); "skill k" is then the k-th vector, and every part below works with the
vectors: the agent's skills in the escape tests are those K vectors, and the x-y traces are
coloured by each vector's direction (hue = the angle of z for D = 2, of its first two components
for D > 2), with a colour wheel, as METRA's figures show them.

The per-skill classification (the paper's supplementary text, automated):
  static              the observation barely changes over the last --static-frac of the
                      episode (`classify.is_static`: mean RMS step < --static-step and max RMS
                      deviation < --static-dev, raw obs units)
  reachable untrained the settled observation lies within the cloud of observations that an
                      untrained controller reaches in its first --untrained-steps steps
                      (uniform random actions and/or the freshly initialised policy of every
                      skill; `classify.reachable_untrained`, standardised nearest-neighbour
                      distance below the --untrained-quantile of the cloud's own NN distances)
  recoverability      from the settled state (last state of the episode, or the terminal one),
                      every skill of the agent (a fresh option, t = 0) and --escape-random
                      random policies run --escape-steps steps; the largest change of the
                      torso from the settled state is measured. move = position change >
                      --thr-position; posture = height change > --thr-height or orientation
                      change > --thr-orientation. Both: recoverable; one: semi-recoverable;
                      neither: unrecoverable. Envs without a torso (no brax state) have only
                      move: recoverable or unrecoverable. Steps after a termination do not count.

Where options end by themselves (--duration fixed or learned: VIC, the proposal), every skill held
for a whole episode is off the option length it trained on, so the report also rolls out K
episodes with options chained as training chains them (each new option drawn from the prior
p(Ω|s0); summary.json's "chained": static per episode, x velocity, options used).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from jaxskills.cli import Parser  # noqa: E402
from jaxskills.jsonio import read_json  # noqa: E402
from jaxskills.train.config import count  # noqa: E402 (integer options, also as 1e3)
from jaxskills.train.rundir import eval_step, not_writable, read_metrics  # noqa: E402

DEFAULTS = dict(
    seed=0, seed_index=0, steps=None, out=None, frame_height=240, frame_width=320, row_frames=8, row_skills=0,
    grid_skills=20, gif_skills=10, gif_frames=100, gif_fps=20, no_frames=False,
    static_frac=0.5, static_step=0.05, static_dev=0.1,
    untrained="both", untrained_episodes=32, untrained_steps=None, untrained_quantile=0.95,
    untrained_threshold=None,
    escape_steps=None, escape_random=8, escape_skills=True, escape_batch=512,
    thr_position=0.5, thr_height=0.1, thr_orientation=0.5, torso=0, cell=1.0, quiet=False,
)


class ReportError(RuntimeError):
    """The run cannot be reported as asked (the CLI prints one line, exit code 2)."""


# --- loading --------------------------------------------------------------------------------
def load_run(run_dir, log=print):
    """(cfg, trainer, step, TrainState, notes) of the newest checkpoint that restores.

    Read-only (nothing in the run is moved aside). The checkpoint is restored against its own
    saved config (so config fields added to the code after the run was written do not refuse
    it); config.json fills the rest with defaults.
    """
    from jaxskills.train.config import config_dict
    from jaxskills.train.trainer import read_newest

    if not os.path.exists(os.path.join(run_dir, "config.json")):
        raise FileNotFoundError(f"{run_dir}: no config.json there (not a run dir)")
    ck_dir = os.path.join(run_dir, "checkpoints")
    if not os.path.isdir(ck_dir) or not os.listdir(ck_dir):
        raise FileNotFoundError(f"{run_dir}: no checkpoints/")
    notes = []
    cfg, tr, got = read_newest(run_dir, log=notes.append)  # shapes only, no buffer memory
    if got is None:
        raise RuntimeError(f"{run_dir}: no usable checkpoint ({'; '.join(notes)})")
    step, st, meta = got
    want, saved = config_dict(cfg), meta.get("config", {})
    diff = sorted(k for k in saved if k in want and saved[k] != want[k])
    if diff:
        notes.append(f"checkpoint {step}: config differs from config.json in {diff}")
    for n in notes:
        log(n)
    return cfg, tr, step, st, notes


def start_room_fn(env):
    """in-start-room predicate on [..., 2] positions for layouts with a start room, else None:
    the env's own `in_start_room` (what eval.json's frac_outside_start_room uses too)."""
    f = getattr(env, "in_start_room", None)
    if f is None or f(np.zeros(2, np.float32)) is None:
        return None
    return lambda xy: np.asarray(f(np.asarray(xy, np.float32)))


# --- the measurements -------------------------------------------------------------------------
def _np(tree):
    import jax

    return jax.tree.map(np.asarray, jax.device_get(tree))


def _untrained_obs(tr, roller, o, key, T, zs):
    """Observations [N, D] of the untrained controllers' first --untrained-steps steps (the
    freshly initialised policy holding each evaluated skill of `zs`)."""
    import jax
    import jax.numpy as jnp

    from jaxskills.analysis import classify

    env, k = roller.env, int(o["untrained_steps"])
    k1, k2, k3 = jax.random.split(key, 3)
    parts = []
    if o["untrained"] in ("random", "both"):
        parts.append(classify.untrained_states(env, k1, int(o["untrained_episodes"]), k))
    if o["untrained"] in ("init", "both"):
        K = len(zs)
        # the policy SACState.init would draw from k2 (only the policy: no critics/optimisers)
        policy0 = jax.jit(lambda k: tr.sac.policy_net.init(
            jax.random.split(k)[0], jnp.zeros((1, tr.sac.obs_size))))(k2)
        z = zs
        # run as long as the main rollout (T steps: the same compiled function), keep k steps
        rec, _ = roller.skills(policy0, z, roller.reset_states(k3, K), T)
        obs, valid = np.asarray(rec["obs"])[:, :k + 1], np.asarray(rec["state_valid"])[:, :k + 1]
        parts.append(obs[valid])
    from jaxskills.envs.obs_norm import raw_obs

    return raw_obs(env, np.concatenate(parts, 0))  # in the env's units, as the thresholds are


def _batched(fn, n_items, batch):
    """Run fn(idx) over index batches of a fixed size (the last one padded, so one compile)."""
    outs = []
    for i in range(0, n_items, batch):
        idx = np.arange(i, i + batch)
        real = idx < n_items
        out = fn(np.where(real, idx, n_items - 1))
        outs.append({k: v[real] for k, v in out.items()})
    return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


def _changes(rec, torso: bool):
    """Largest change from the first state over each rollout: dict of [n] arrays."""
    from jaxskills.analysis import classify

    sv = np.asarray(rec["state_valid"])
    m = lambda a: np.where(sv[..., None], a, a[:, :1])  # noqa: E731 - no change after termination
    if torso:
        return classify.torso_changes(pos=m(np.asarray(rec["torso_pos"])),
                                      rot=m(np.asarray(rec["torso_rot"])), time_axis=1)
    p = m(np.asarray(rec["pos"], np.float64))
    d = np.linalg.norm(p - p[:, :1], axis=-1).max(1)
    return {"position": d, "height": np.zeros_like(d), "orientation": np.zeros_like(d)}


def escape_steps(o, cfg) -> int:
    """--escape-steps, by default the paper's 100 steps or the run's episode length if shorter
    (a window longer than the episodes the skills were trained on measures something else)."""
    return int(o["escape_steps"]) if o["escape_steps"] is not None else min(100, cfg.episode_length)


def untrained_steps(o, cfg) -> int:
    """--untrained-steps, by default the first 100 steps or the run's whole episode if shorter (the
    skills' own episodes are no longer)."""
    return int(o["untrained_steps"]) if o["untrained_steps"] is not None else min(100, cfg.episode_length)


def escape_tests(roller, policy, last, o, key, K, zs=None):
    """For each settled state k: changes by every skill [K, K] and by random policies [K, M].
    zs: the K skills the agent tries (default: the integer skills 0..K−1; a continuous run's
    evaluated vectors [K, D])."""
    import jax
    import jax.numpy as jnp

    from jaxskills.analysis.rollout import has_torso, take_states

    T, M = int(o["escape_steps"]), int(o["escape_random"])
    torso = has_torso(roller.env)
    out = {}
    if o["escape_skills"]:
        n = K * K
        start_of = np.repeat(np.arange(K), K)  # row r: settled state r // K, skill r % K
        z_of = np.tile(np.arange(K), K)
        zs = np.arange(K, dtype=np.int32) if zs is None else np.asarray(zs)

        def run(idx):
            rec, _ = roller.skills(policy, jnp.asarray(zs[z_of[idx]]), take_states(last, start_of[idx]),
                                   T, light=True)
            return _changes(_np(rec), torso)

        ch = _batched(run, n, min(int(o["escape_batch"]), n))
        out["skills"] = {k: v.reshape(K, K) for k, v in ch.items()}
    if M > 0:
        n = K * M
        start_of = np.repeat(np.arange(K), M)
        keys = jax.random.split(key, -(-n // min(int(o["escape_batch"]), n)))
        counter = iter(range(len(keys)))

        def run(idx):
            rec, _ = roller.random(take_states(last, start_of[idx]), keys[next(counter)], T,
                                   light=True)
            return _changes(_np(rec), torso)

        ch = _batched(run, n, min(int(o["escape_batch"]), n))
        out["random"] = {k: v.reshape(K, M) for k, v in ch.items()}
    return out


def classify_escapes(esc, o, torso: bool):
    """Recoverability classes [K] for 'all' (skills and random), 'skills' and 'random'."""
    from jaxskills.analysis import classify

    thr = {"position": o["thr_position"], "height": o["thr_height"],
           "orientation": o["thr_orientation"]}
    res = {}
    sets = dict(esc)
    if len(esc) == 2:
        sets["all"] = {k: np.concatenate([esc["skills"][k], esc["random"][k]], 1)
                       for k in esc["skills"]}
    for name, ch in sets.items():
        if torso:
            res[name] = classify.recoverability(ch, thr)
        else:  # position only: recoverable or not
            move = np.asarray(ch["position"]).max(-1) > thr["position"]
            res[name] = np.where(move, "recoverable", "unrecoverable")
    if "all" not in res and sets:
        res["all"] = res[next(iter(sets))]
    return res


# --- the report -------------------------------------------------------------------------------
def _word(n, zero="no"):
    words = (zero, "one", "two", "three", "four", "five", "six", "seven", "eight", "nine",
             "ten", "eleven", "twelve")
    return words[n] if 0 <= n < len(words) else str(n)


def _options_end(n):
    return "option ends" if n == 1 else "options end"


def paper_text(counts, K, o, torso, has_esc):
    s = [f"Out of {K} options, {_word(counts['static'], 'none')} "
         f"{'holds' if counts['static'] == 1 else 'hold'} a static state over the last "
         f"{o['static_frac']:.0%} of the episode."]
    s.append(f"{_word(counts['reachable_untrained'], 'none').capitalize()} of the settled states "
             f"{'is' if counts['reachable_untrained'] == 1 else 'are'} "
             f"easily reached with no training whatsoever (an untrained controller gets as close "
             f"within its first {o['untrained_steps']} steps).")
    if has_esc:
        if torso:
            n = counts["unrecoverable"]
            s.append(f"Furthermore, {_word(n)} {_options_end(n)} up in states that "
                     f"are completely unrecoverable, {_word(counts['semi-recoverable'], 'none')} in "
                     f"semi-recoverable states, and {_word(counts['recoverable'], 'none')} in recoverable "
                     f"states (from which some skill of the agent or a random policy changes the "
                     f"torso's position by more than {o['thr_position']} and its height by more "
                     f"than {o['thr_height']} or orientation by more than {o['thr_orientation']} rad "
                     f"within {o['escape_steps']} steps).")
        else:
            n = counts["unrecoverable"]
            s.append(f"{_word(n).capitalize()} {_options_end(n)} in states no "
                     f"skill or random policy leaves by more than {o['thr_position']} within "
                     f"{o['escape_steps']} steps; {_word(counts['recoverable'])} are recoverable.")
    return " ".join(s)


def _per_skill_rows(K, ret, xvel, length, acc, static, st_step, st_dev, reach, reach_d, esc, classes, torso,
                    zs=None):
    """One dict per skill: its rollout's numbers, its classification and its escape tests; for
    skill vectors zs [K, D] (continuous) also the vector and its direction (degrees, of the first
    two components)."""
    from jaxskills.analysis.plots import skill_angles

    vec = zs is not None and np.ndim(zs) == 2
    deg = np.degrees(skill_angles(zs)) if vec and np.shape(zs)[1] >= 2 else None
    per_skill = []
    for k in range(K):
        row = {"skill": k}
        if vec:
            row["skill_vector"] = [round(float(v), 4) for v in zs[k]]
            if deg is not None:
                row["direction_deg"] = round(float(deg[k]), 1)
        row.update({"return": float(ret[k]), "x_velocity": float(xvel[k]),
               "length": int(length[k]), "disc_acc": float(acc[k]),
               "static": bool(static[k]), "static_step": float(st_step[k]),
               "static_dev": float(st_dev[k]), "reachable_untrained": bool(reach[k]),
               "untrained_dist": float(reach_d[k])})
        for name, ch in esc.items():
            for m in ("position", "height", "orientation") if torso else ("position",):
                row[f"{name}_max_{m}"] = float(np.asarray(ch[m][k]).max())
            if name == "skills":
                row["best_escape_skill"] = int(np.argmax(ch["position"][k]))
        for name, c in classes.items():
            row["recoverability" if name == "all" else f"recoverability_{name}"] = str(c[k])
        per_skill.append(row)
    return per_skill


def _coverage(env, rec, settled_idx, o, per_skill):
    """Cells visited, final positions and (mazes) the start room left, per skill and in all; adds
    unique_cells to each per-skill row."""
    from jaxskills.envs.coverage import unique_cells

    K, sv = len(per_skill), rec["state_valid"]
    xy = rec["pos"]
    final_xy = xy[np.arange(K), settled_idx]
    coverage = {"cell": o["cell"],
                "unique_cells": int(unique_cells(xy, o["cell"], sv)),
                "unique_cells_per_skill": [int(unique_cells(xy[k], o["cell"], sv[k]))
                                           for k in range(K)],
                "final_pos": final_xy}
    room = start_room_fn(env)
    if room is not None:
        outside = ~np.asarray(room(final_xy), bool)
        coverage["frac_outside_start_room"] = float(outside.mean())
        coverage["outside_start_room"] = outside
        ever = ~np.asarray(room(xy), bool) & sv
        coverage["frac_ever_outside_start_room"] = float(ever.any(1).mean())
    for k in range(K):
        per_skill[k]["unique_cells"] = coverage["unique_cells_per_skill"][k]
    return coverage


def skill_labels(zs) -> list:
    """"skill k" for each skill; for 2-D skill vectors with their direction, "skill k (45°)"."""
    if np.ndim(zs) == 2 and np.shape(zs)[1] == 2:
        from jaxskills.analysis.plots import skill_angles

        return [f"skill {k} ({d:.0f}°)" for k, d in enumerate(np.degrees(skill_angles(zs)))]
    return [f"skill {k}" for k in range(len(zs))]


def _frames(env, rec, settled_idx, o, K, P, labels=None):
    """The skills' frames (MuJoCo's renderer, or matplotlib for envs without one): one row per
    skill (skills.png), the final poses of sampled skills, and GIFs. Returns (images, GIFs by
    skill, which skills each shows)."""
    from jaxskills.analysis import render
    from jaxskills.analysis.frames import StateDrawer, frame_indices, skill_frames

    H, W = int(o["frame_height"]), int(o["frame_width"])
    row_sk = list(range(K if not o["row_skills"] else min(K, int(o["row_skills"]))))
    rng = np.random.default_rng(int(o["seed"]))
    grid_sk = sorted(rng.choice(K, min(K, int(o["grid_skills"])), replace=False).tolist())
    gif_sk = list(range(min(K, int(o["gif_skills"]))))
    drawer = None if env.has_renderer else StateDrawer(env, H, W)
    labels = labels or [f"skill {k}" for k in range(K)]
    rows_f, rows_t, final_f, imgs, frame_files = {}, {}, {}, {}, {}
    for k in sorted(set(row_sk) | set(grid_sk) | set(gif_sk)):
        n_valid = int(settled_idx[k]) + 1
        want = {"row": frame_indices(n_valid, int(o["row_frames"])) if k in row_sk else [],
                "final": [n_valid - 1],
                "gif": frame_indices(n_valid, int(o["gif_frames"])) if k in gif_sk else []}
        idx = np.unique(np.concatenate([np.asarray(v, int) for v in want.values()]))
        fr = skill_frames(env, rec, k, idx, H, W, drawer, label=labels[k])
        pick = lambda ii: fr[np.searchsorted(idx, ii)]  # noqa: E731
        if k in row_sk:
            rows_f[k], rows_t[k] = pick(want["row"]), want["row"]
        final_f[k] = pick(want["final"])[0]
        if k in gif_sk:
            frame_files[k] = render.save_gif(pick(want["gif"]), P(f"skill_{k}.gif"),
                                             int(o["gif_fps"]))
    imgs["skills"] = render.skill_rows_figure(
        [rows_f[k] for k in row_sk], P("skills.png"), max(len(rows_t[k]) for k in row_sk),
        labels=[labels[k] for k in row_sk], times=[rows_t[k] for k in row_sk])
    imgs["final_poses"] = render.final_pose_grid(np.stack([final_f[k] for k in grid_sk]),
                                                 P("final_poses.png"), min(5, len(grid_sk)),
                                                 labels=[labels[k] for k in grid_sk])
    return imgs, frame_files, {"row_skills": row_sk, "grid_skills": grid_sk, "gif_skills": gif_sk}


# training.png's curves, those the run logs: the option objectives', then METRA / LSD / DADS's and
# the controller's (`objectives/metra.py`, `dads.py`, `controller.py`), then the env's return
TRAINING_KEYS = ("disc_loss", "disc_acc", "fresh_acc", "fresh_prior_acc", "mi_bits", "fresh_mi_bits",
                 "prior_loss", "prior_entropy", "valor_k", "metra_reward", "phi_dist_sq", "dual_lambda",
                 "phi_sigma_max", "dyn_loss", "dads_reward", "meta_q_loss", "segment_return", "ep_return")


def _figures(env, rec, rows, ret, xvel, acc, esc, o, torso, K, P, zs=None):
    """training.png (metrics.jsonl's curves), the per-skill bars, x-y traces and escape.png. zs:
    the skill vectors [K, D] of a continuous run: its traces are coloured by their direction."""
    from jaxskills.analysis import plots
    from jaxskills.analysis.coverage import plot_traces
    from jaxskills.analysis.frames import state_xy

    imgs, sv = {}, rec["state_valid"]
    vec = zs is not None and np.ndim(zs) == 2 and np.shape(zs)[1] >= 2
    colors = plots.direction_colors(zs) if vec else None
    keys = [k for k in TRAINING_KEYS
            if any(k in r for r in rows)]  # (fresh_*: on the interval's option ends, before q trains on them)
    if rows and keys:
        imgs["training"] = plots.plot_training_curves(rows, keys, P("training.png"))
    imgs["return"] = plots.plot_per_skill_bars(ret, "return (env reward)", P("return.png"),
                                               title="per-skill return")
    imgs["velocity"] = plots.plot_per_skill_bars(xvel, "mean forward velocity", P("velocity.png"),
                                                 title="per-skill forward velocity")
    if np.isfinite(acc).any():
        imgs["accuracy"] = plots.plot_per_skill_bars(np.nan_to_num(acc), "discriminator accuracy",
                                                     P("accuracy.png"),
                                                     title="discriminator accuracy on the rollout")
    if getattr(env, "has_position", False):
        import matplotlib.pyplot as plt

        if getattr(env, "name", "") == "mountain_car":
            tr_xy = [state_xy(env, rec, k)[sv[k]] for k in range(K)]
            imgs["xy"] = plots.plot_xy_traces(tr_xy, P("xy.png"), title="position-velocity traces",
                                              xlabel="position", ylabel="velocity",
                                              labels=[f"skill {k}" for k in range(K)] if K <= 20 and not vec else None,
                                              colors=colors, wheel=zs if vec else None)
        else:
            tr_xy = [np.where(sv[k][:, None], rec["pos"][k], np.nan)[None] for k in range(K)]
            lay = env if (hasattr(env, "segments") or hasattr(env, "walls")) else None
            title = "x-y traces (torso)" if torso else "x-y traces"
            if vec:
                title += ", coloured by skill direction"
            fig = plot_traces(tr_xy, lay, None, title=title, colors=colors)
            if vec:
                fig.tight_layout()
                plots.add_direction_wheel(fig, zs, fig.axes[0])
            fig.savefig(P("xy.png"), dpi=120, bbox_inches="tight")
            plt.close(fig)
            imgs["xy"] = P("xy.png")
    if esc:
        imgs["escape"] = _escape_plot(esc, o, P("escape.png"), torso)
    return imgs


def skill_space(zs) -> dict:
    """What the report's "skill k" is: {"space": "discrete"} for integer skills; for skill
    vectors zs [K, D] the space, D, the vectors and the sentence the page shows."""
    if np.ndim(zs) != 2:
        return {"space": "discrete"}
    K, D = np.shape(zs)
    hue = ("the angle of z" if D == 2 else f"the angle of z's first two components (z₁, z₂) of its {D}: "
           "the direction of its projection on them")
    which = ("the compass directions E, NE, N, ... first, any others from a fixed key" if D == 2
             else "drawn from a fixed key")
    text = (f"Continuous skills (D = {D}): z ~ N(0, I) at unit length, held for the episode. The report "
            f"rolls out the run's {K} evaluated unit vectors ({which}; eval.json's skill_vectors); "
            f"skill k is the k-th of them (its vector and direction in the per-skill table), and the escape "
            f"tests try those {K} vectors as the agent's skills. The x-y traces are coloured by skill "
            f"direction: hue = {hue} (the wheel).")
    return {"space": "continuous", "dim": int(D), "vectors": np.round(np.asarray(zs, np.float64), 6).tolist(),
            "text": text}


def static_episodes(obs, length, o):
    """(step, dev, static) per episode of raw observations obs [n, T+1, D] (s_0..s_T) with
    `length` [n] valid steps: `classify.static_scores` up to each episode's last state (the
    terminal one, or s_T), static where both are below the report's thresholds."""
    from jaxskills.analysis import classify

    n = obs.shape[0]
    st_step, st_dev = np.zeros(n), np.zeros(n)
    for k in range(n):
        st_step[k], st_dev[k] = classify.static_scores(obs[k, :length[k] + 1], o["static_frac"])
    return st_step, st_dev, (st_step < o["static_step"]) & (st_dev < o["static_dev"])


def chained_options(tr, roller, policy, obj_state, key, n, T, o, path=None) -> dict:
    """n deterministic episodes of T steps with options chained as in training (`Roller.chained`:
    a new option from the prior p(Ω|s0) wherever one ends), from fresh initial states: how the
    agent of a learned prior and option switching behaves when used, where every option held for
    a whole episode (the report's other rollouts) is off the option length it trained on. Per
    episode: static (over the last `static_frac`, the held options' thresholds), x velocity, the
    number of options it used; with the distinct options over all episodes. `path`: also draw
    each episode's x position over time, coloured by option (`plots.plot_chained`)."""
    import jax

    from jaxskills.envs.obs_norm import raw_obs

    k_start, k_opt = jax.random.split(key)
    rec = _np(roller.chained(policy, obj_state, roller.reset_states(k_start, n), k_opt, T)[0])
    valid = rec["valid"]
    length = valid.sum(1)
    xvel = (rec["x_vel"][:, 1:] * valid).sum(1) / np.maximum(length, 1)
    st_step, st_dev, static = static_episodes(raw_obs(tr.venv.env, rec["obs"]), length, o)
    starts = ((rec["option_t"] == 0) & valid).sum(1)
    opts = rec["option"]
    distinct = len(np.unique(opts[valid])) if opts.ndim == 2 else None  # (a skill vector space: none)
    fastest = int(np.argmax(np.abs(xvel)))
    text = (f"Chained as in training (a new option from the prior wherever one ends): {int(static.sum())} of "
            f"{n} episodes static over the last {o['static_frac']:.0%}; {starts.mean():.1f} options per episode"
            + (f", {distinct} distinct over all {n}" if distinct is not None else "")
            + f"; mean |x velocity| {np.abs(xvel).mean():.2f}, fastest episode {xvel[fastest]:+.2f}")
    out = {"episodes": int(n), "steps": int(T), "static": int(static.sum()),
           "static_step": st_step.tolist(), "static_dev": st_dev.tolist(),
           "x_velocity": xvel.tolist(), "options_per_episode": starts.tolist(), "distinct_options": distinct}
    env = tr.venv.env
    if getattr(env, "has_position", False):  # where the chained episodes go: cells, the start room
        from jaxskills.envs.coverage import unique_cells

        out["unique_cells"] = int(unique_cells(rec["pos"], o["cell"], rec["state_valid"]))
        text += f"; {out['unique_cells']} {o['cell']}x{o['cell']} cells visited"
        room = start_room_fn(env)
        if room is not None:
            out["frac_outside_start_room"] = float((~np.asarray(room(rec["pos"][np.arange(n), length]),
                                                                 bool)).mean())
            text += f", {out['frac_outside_start_room']:.0%} ending outside the start room"
    if path:
        from jaxskills.analysis import plots

        plots.plot_chained(rec["pos"][..., 0], opts if opts.ndim == 2 else np.zeros(opts.shape[:2], int),
                           valid, path)
    return {**out, "text": text + "."}


def make_report(run_dir, **opts):
    """Write report.html, summary.json and the figures for RUN_DIR; returns the summary dict."""
    import jax
    import jax.numpy as jnp

    from jaxskills.analysis import classify, html
    from jaxskills.analysis.rollout import Roller, has_torso
    from jaxskills.objectives.presets import resolve_axes

    o = {**DEFAULTS, **opts}
    unknown = set(opts) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"unknown option(s): {sorted(unknown)}")
    log = (lambda m: None) if o["quiet"] else (lambda m: print(m, file=sys.stderr, flush=True))
    timings, t_all = {}, time.time()

    def tick(name, t0):
        timings[name] = round(time.time() - t0, 2)
        log(f"  {name}: {timings[name]:.1f}s")

    out_dir = o["out"] or os.path.join(run_dir, "report")
    page_dir = o["out"] or run_dir  # report.html and summary.json: beside the figures with --out
    if os.path.exists(os.path.join(run_dir, "config.json")) and not_writable(out_dir):
        raise ReportError(f"{not_writable(out_dir)} is not writable (read-only or no permission)"
                          + ("" if o["out"] else f"; give --out ELSEWHERE to write the report there"))
    t0 = time.time()
    cfg, tr, step, ts, notes = load_run(run_dir, log)
    ev_step = eval_step(run_dir)
    if ev_step is not None and ev_step != step:
        notes.append(f"eval.json evaluates the checkpoint at env step {ev_step:,}; this report the one at "
                     f"{step:,}")
    if cfg.num_seeds > 1:  # a --num-seeds run: report one of its seeds
        if not 0 <= int(o["seed_index"]) < cfg.num_seeds:
            raise ReportError(f"--seed-index {o['seed_index']}: must be in [0, --num-seeds ({cfg.num_seeds}))")
        ts = tr.seed_state(ts, int(o["seed_index"]))
        notes.append(f"--num-seeds {cfg.num_seeds} run: reporting seed index {o['seed_index']} "
                     f"(seed {tr.seeds[int(o['seed_index'])]})")
    elif int(o["seed_index"]) != 0:
        raise ReportError(f"--seed-index {o['seed_index']}: this run trained one seed (--num-seeds 1)")
    o["escape_steps"] = escape_steps(o, cfg)
    o["untrained_steps"] = untrained_steps(o, cfg)
    os.makedirs(out_dir, exist_ok=True)  # only once the run has loaded: a refused dir stays as it was
    tick("load", t0)
    env = tr.venv.env
    K = int(tr.objective.num_options)
    T = int(o["steps"] or cfg.episode_length)
    torso = has_torso(env)
    roller = Roller(tr, o["torso"])
    key = jax.random.PRNGKey(int(o["seed"]))
    k_roll, k_untr, k_esc = jax.random.split(key, 3)
    policy = ts.sac.policy
    z = tr.objective.eval_skills(1)  # the K integer skills, or a continuous space's K fixed vectors [K, D]
    zs = np.asarray(z)
    skills = skill_space(zs)
    if skills["space"] == "continuous":
        notes.append(skills["text"])
    log(f"report of {run_dir}: {cfg.algo} on {cfg.env}, checkpoint at env step {step:,}, "
        f"{K} {'evaluated skill vectors' if skills['space'] == 'continuous' else 'skills'} x {T} steps")

    # 1. every skill, one deterministic episode
    t0 = time.time()
    rec_j, last = roller.skills_from_reset(policy, z, k_roll, T)
    rec = _np(rec_j)
    valid = rec["valid"]
    length = valid.sum(1)
    ret = (rec["reward"] * valid).sum(1)
    xvel = (rec["x_vel"][:, 1:] * valid).sum(1) / np.maximum(length, 1)
    acc = np.asarray(jax.jit(tr.objective.eval_accuracy)(ts.obj, rec_j["obs"][:, 1:], z,
                                                         rec_j["valid"]), np.float64)
    tick("rollout", t0)

    # 2. static, reachable untrained
    t0 = time.time()
    from jaxskills.envs.obs_norm import raw_obs

    obs = raw_obs(env, rec["obs"])  # the static thresholds are in the env's units
    settled_idx = length  # s_L: the terminal state, or s_T
    settled_obs = obs[np.arange(K), settled_idx]
    st_step, st_dev, static = static_episodes(obs, length, o)
    ref = _untrained_obs(tr, roller, o, k_untr, T, z)
    reach, reach_d, reach_thr = classify.reachable_untrained(
        settled_obs, ref, o["untrained_threshold"], o["untrained_quantile"])
    tick("static+untrained", t0)

    # 2b. options chained as training chains them (where options end by themselves within the
    # episode: a fixed option of T or more steps is the held episode of 1. again)
    chained = None
    duration = resolve_axes(cfg)["duration"]
    if duration == "learned" or (duration == "fixed" and cfg.option_length < T):
        t0 = time.time()
        chained = chained_options(tr, roller, policy, ts.obj, jax.random.fold_in(key, 4), K, T, o,
                                  os.path.join(out_dir, "chained.png"))
        tick("chained", t0)

    # 3. recoverability
    t0 = time.time()
    esc = escape_tests(roller, policy, last, o, k_esc, K, zs)
    classes = classify_escapes(esc, o, torso) if esc else {}
    tick("escape", t0)

    per_skill = _per_skill_rows(K, ret, xvel, length, acc, static, st_step, st_dev, reach, reach_d,
                                esc, classes, torso, zs)

    cls_in = {"static": static, "reachable_untrained": reach}
    if "all" in classes:
        cls_in["recoverability"] = classes["all"]
    counts = classify.summarize(cls_in)
    by_set = {name: {c: int((np.asarray(v) == c).sum()) for c in classify.RECOVERABILITY}
              for name, v in classes.items()}
    text = paper_text(counts, K, o, torso, bool(classes))

    # 4. coverage
    coverage = _coverage(env, rec, settled_idx, o, per_skill) if getattr(env, "has_position", False) else None

    # 5. figures
    t0 = time.time()
    P = lambda name: os.path.join(out_dir, name)  # noqa: E731
    bad = []
    rows = read_metrics(run_dir, bad)
    if bad:
        notes.append(f"metrics.jsonl line(s) {', '.join(map(str, bad))}: not rows, left out of the curves")
    imgs = _figures(env, rec, rows, ret, xvel, acc, esc, o, torso, K, P, zs)
    if chained:
        imgs["chained"] = P("chained.png")
    tick("plots", t0)

    t0 = time.time()
    frame_files, summary_frames = {}, {}
    if not o["no_frames"]:
        shown, frame_files, summary_frames = _frames(env, rec, settled_idx, o, K, P, skill_labels(zs))
        imgs.update(shown)
    tick("frames", t0)

    # 6. summary + page
    summary = {
        "run_dir": os.path.abspath(run_dir), "algo": cfg.algo, "env": cfg.env,
        "checkpoint_step": int(step), "num_skills": K, "rollout_steps": T, "skills": skills,
        "renderer": "mujoco" if env.has_renderer else "matplotlib",
        "options": o, "notes": notes,
        "totals": {"mean_return": float(ret.mean()), "mean_x_velocity": float(xvel.mean()),
                   "mean_disc_acc": float(np.nanmean(acc)) if np.isfinite(acc).any() else None},
        "classification": {**counts, "text": text, "recoverability_by_controllers": by_set,
                           "untrained_threshold": reach_thr, "untrained_reference_states": len(ref),
                           "thresholds": {"position": o["thr_position"], "height": o["thr_height"],
                                          "orientation": o["thr_orientation"]},
                           "has_torso": torso},
        "coverage": coverage, "chained": chained, "per_skill": per_skill, "frames": summary_frames,
        "eval_json": read_json(os.path.join(run_dir, "eval.json")),
        "comparison": read_json(os.path.join(run_dir, "comparison.json")),  # finetune runs
        "files": {k: os.path.relpath(v, page_dir) for k, v in imgs.items()}
        | {f"gif_{k}": os.path.relpath(v, page_dir) for k, v in frame_files.items()},
        "timings_s": timings,
    }
    sections = _sections(summary, imgs, frame_files, cfg, rows)
    t0 = time.time()
    html.write_summary(page_dir, summary)
    page = html.write_report(page_dir, sections,
                             title=f"jaxskills report: {cfg.algo} on {cfg.env} "
                                   f"({os.path.basename(os.path.abspath(run_dir))})")
    tick("write", t0)
    timings["total"] = round(time.time() - t_all, 2)
    html.write_summary(page_dir, summary)  # with the total
    summary["page"] = page
    log(f"wrote {page}, {os.path.join(page_dir, 'summary.json')} and {out_dir}/ "
        f"({timings['total']:.0f}s)")
    log(text)
    return summary


def _escape_plot(esc, o, path, torso):
    from jaxskills.analysis.plots import plt

    fig = escape_figure(esc, o, torso)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)


def escape_figure(esc, o, torso):
    """Per skill, the largest change any skill / a random policy makes from its settled state:
    torso position, height and orientation, or (no torso: a point) the position alone."""
    from jaxskills.analysis.plots import plt

    ms = ("position", "height", "orientation") if torso else ("position",)
    thr = {"position": o["thr_position"], "height": o["thr_height"],
           "orientation": o["thr_orientation"]}
    K = next(iter(esc.values()))["position"].shape[0]
    fig, axes = plt.subplots(len(ms), 1, figsize=(max(5, 0.25 * K + 2), 2.2 * len(ms)),
                             squeeze=False)
    x = np.arange(K)
    wdt = 0.8 / len(esc)
    for ax, m in zip(axes[:, 0], ms):
        for i, (name, ch) in enumerate(esc.items()):
            ax.bar(x + (i - (len(esc) - 1) / 2) * wdt, np.asarray(ch[m]).max(-1), wdt,
                   label=f"best of {'the agent skills' if name == 'skills' else 'random policies'}")
        ax.axhline(thr[m], color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"max {m} change", fontsize=8)
        ax.set_xticks(x, [str(i) for i in x], fontsize=7 if K > 20 else 9)
    axes[0, 0].legend(fontsize=7)
    axes[0, 0].set_title(f"largest {'torso' if torso else 'position'} change within {o['escape_steps']} "
                         f"steps\nfrom each settled state (dashed: threshold)", fontsize=9)
    axes[-1, 0].set_xlabel("skill (settled state)")
    fig.tight_layout()
    return fig


def _sections(s, imgs, gifs, cfg, rows):
    vec = s.get("skills", {}).get("space") == "continuous"
    xy_cap = "traces"
    if vec:
        d = s["skills"]["dim"]
        xy_cap = ("traces of the evaluated skill vectors, coloured by direction: hue = the angle of z (wheel: "
                  "the colour of each direction, dots: the skills)" if d == 2 else
                  f"traces of the evaluated skill vectors, coloured by direction: hue = the angle of z's first "
                  f"two components (of D = {d}), the direction of z projected on them (wheel: the colour of "
                  f"each direction, dots: the skills)")
    cap = {"training": "the objective's losses and accuracy over training (metrics.jsonl)",
           "skills": "one row per skill: frames across its deterministic episode (paper Fig. 1)",
           "final_poses": "final poses of sampled skills (paper supplementary figure)",
           "return": "per-skill return (env reward)", "velocity": "per-skill forward velocity",
           "accuracy": "per-skill discriminator accuracy", "xy": xy_cap,
           "chained": "x position over time of the chained episodes, each stretch coloured by its option",
           "escape": f"largest {'torso' if s['classification']['has_torso'] else 'position'} change "
                     f"from each settled state"}
    img = lambda *ks: [(cap[k], imgs[k]) for k in ks if k in imgs]  # noqa: E731
    c = s["classification"]
    o = s["options"]
    run = {"algo": s["algo"], "env": s["env"], "checkpoint env step": s["checkpoint_step"],
           "skills": s["num_skills"], "rollout steps": s["rollout_steps"],
           "renderer": s["renderer"], "preset": cfg.preset, "total_steps": cfg.total_steps,
           "num_envs": cfg.num_envs}
    if vec:
        run["skill space"] = f"continuous, D = {s['skills']['dim']} ({s['num_skills']} evaluated vectors)"
    from jaxskills.analysis.plots import curve_points

    for k in ("disc_loss", "disc_acc", "mi_bits", "fresh_acc", "fresh_prior_acc", "fresh_mi_bits"):
        pts = curve_points(rows or [], k)  # the last interval with a value (fresh_*: NaN where none ended)
        if pts:
            run[f"final {k}"] = pts[-1][1]
    out = [{"title": "Run", "table": run, "text": "\n\n".join(s["notes"])},
           {"title": "What the skills do", "images": img("skills", "final_poses")
            + [(f"skill {k}", p) for k, p in gifs.items()]},
           {"title": "Training", "images": img("training")},
           {"title": "Per skill", "images": img("return", "velocity", "accuracy", "xy")}]
    if s["coverage"]:
        cov = {k: v for k, v in s["coverage"].items()
               if k in ("cell", "unique_cells", "frac_outside_start_room",
                        "frac_ever_outside_start_room")}
        out.append({"title": "Coverage", "table": cov,
                    "text": f"Unique {o['cell']}x{o['cell']} cells visited by all skills together"
                            + (" ; fraction of skills ending outside the start room."
                               if "frac_outside_start_room" in cov else ".")})
    if s.get("chained"):
        out.append({"title": "Options chained as in training", "text": s["chained"]["text"],
                    "images": img("chained")})
    counts = {k: c[k] for k in ("n_options", "static", "reachable_untrained", "unrecoverable",
                                "semi-recoverable", "recoverable") if k in c}
    by = c.get("recoverability_by_controllers", {})
    txt = c["text"]
    if by:
        txt += "\n\nRecoverability by controller set: " + "; ".join(
            f"{name}: " + ", ".join(f"{v} {k}" for k, v in d.items()) for name, d in by.items())
    txt += (f"\n\nThresholds: static step < {o['static_step']}, dev < {o['static_dev']} (last "
            f"{o['static_frac']:.0%}); untrained: NN distance < {c['untrained_threshold']:.3g} std "
            f"({c['untrained_reference_states']} reference states, {o['untrained']}); escape: "
            f"position > {o['thr_position']}, height > {o['thr_height']}, orientation > "
            f"{o['thr_orientation']} rad within {o['escape_steps']} steps.")
    comp = s.get("comparison")
    if comp:  # experiments.finetune: the finetuned skill against SAC from scratch, same budget
        fig = os.path.join(s["run_dir"], "comparison.png")
        tab = {f"{who} {k}": v for who in ("finetune", "scratch") for k, v in comp.get(who, {}).items()
               if not isinstance(v, list)}
        vec = comp.get("skill_vector")  # over continuous skills: the vector held
        which = f"skill {comp.get('skill')}" + (f" (z = {', '.join(f'{v:.3g}' for v in vec)})" if vec else "")
        out.append({"title": f"Finetuning {which} vs SAC from scratch",
                    "table": tab, "images": [("training return, finetuned skill vs SAC from scratch "
                                              "(same config, seed and budget)", fig)]
                    if os.path.exists(fig) else []})
    ev = s.get("eval_json") or {}
    if "controller_return" in ev:  # experiments.controller
        keys = ("switch_every", "controller_return", "random_skills_return", "best_skill", "best_skill_return",
                "mean_skill_vector", "mean_skill_vector_length")  # (the last two: over skill vectors)
        out.append({"title": "Skill controller", "table": {
            k: np.asarray(ev[k]) if isinstance(ev[k], list) else ev[k] for k in keys if k in ev},
            "text": "greedy meta-policy vs a random skill every k steps (uniform, or over skill vectors from "
                    "their prior) vs the best single skill held for the whole episode"})
    out.append({"title": "Classification", "text": txt, "table": counts,
                "images": img("escape")})
    cols = [k for k in s["per_skill"][0] if k not in ("static_dev",)]
    out.append({"title": "Per-skill numbers",
                "table": [{k: r[k] for k in cols if k in r} for r in s["per_skill"]]})
    out.append({"title": "Timings (s)", "table": s["timings_s"]})
    return out


# --- command line -----------------------------------------------------------------------------
def _defaulted(group, defaults, specs):
    """Options (flag, type, help) whose default is defaults[flag's name], shown in the help."""
    for flag, typ, help in specs:
        group.add_argument(flag, type=count if typ is int else typ, default=defaults[flag[2:].replace("-", "_")],
                           help=f"{help} (default: %(default)s)".lstrip())


# options that must be at least this (checked before the run loads)
_MINIMUM = {"steps": 1, "frame_height": 8, "frame_width": 8, "row_frames": 1, "row_skills": 0,
            "grid_skills": 1, "gif_skills": 0, "gif_frames": 1, "gif_fps": 1, "untrained_episodes": 1,
            "untrained_steps": 1, "escape_steps": 1, "escape_random": 0, "escape_batch": 1, "seed_index": 0,
            "seed": 0}


def check_options(o) -> list:
    """One line per option out of range (None: the option's default from the run)."""
    errs = [f"--{k.replace('_', '-')} must be >= {lo}, got {o[k]}" for k, lo in _MINIMUM.items()
            if o.get(k) is not None and o[k] < lo]
    for k in ("static_frac", "untrained_quantile"):
        if not 0 < o[k] <= 1:
            errs.append(f"--{k.replace('_', '-')} must be in (0, 1], got {o[k]}")
    return errs


def build_parser():
    d = DEFAULTS
    p = Parser(prog="python -m jaxskills.report", description=__doc__,
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", help="a run dir (config.json, checkpoints/, metrics.jsonl)")
    a = p.add_argument
    a("--seed", type=count, default=d["seed"], help="PRNG seed of the rollouts (default: %(default)s)")
    a("--steps", type=count, default=None, help="rollout length (default: the run's --episode-length)")
    a("--out", default=None, help="folder for the figures, report.html and summary.json; nothing is then "
                                   "written in RUN_DIR (default: the figures in RUN_DIR/report, the page "
                                   "and summary.json in RUN_DIR)")
    a("--seed-index", type=count, default=d["seed_index"],
      help="which seed of a --num-seeds run to report (default: %(default)s)")
    g = p.add_argument_group("frames")
    _defaulted(g, d, [("--frame-height", int, ""), ("--frame-width", int, ""),
                      ("--row-frames", int, "frames per skill row in skills.png"),
                      ("--row-skills", int, "rows in skills.png: the first N skills, 0 = all"),
                      ("--grid-skills", int, "skills sampled for final_poses.png"),
                      ("--gif-skills", int, "GIFs for the first N skills, 0 = none"),
                      ("--gif-frames", int, "frames per GIF, evenly over the episode"), ("--gif-fps", int, "")])
    g.add_argument("--no-frames", action="store_true", help="skip rendering (numbers and plots only)")
    g = p.add_argument_group("classification")
    _defaulted(g, d, [("--static-frac", float, "static: judged over the last fraction of the episode"),
                      ("--static-step", float, "static: mean RMS per-step obs change below this"),
                      ("--static-dev", float, "static: max RMS deviation from the segment mean below this")])
    g.add_argument("--untrained", choices=("random", "init", "both"), default=d["untrained"],
                   help="untrained controllers: uniform random actions, the freshly initialised "
                        "policy (every skill), or both (default: %(default)s)")
    _defaulted(g, d, [("--untrained-episodes", int, "random-action episodes")])
    g.add_argument("--untrained-steps", type=int, default=None,
                   help="first k steps of each untrained episode (default: 100, or the run's "
                        "--episode-length if shorter)")
    _defaulted(g, d, [("--untrained-quantile", float, "threshold = this quantile of the reference's own NN distances")])
    g.add_argument("--untrained-threshold", type=float, default=None,
                   help="fixed NN distance threshold in std units (default: from the quantile)")
    g.add_argument("--escape-steps", type=count, default=None,
                   help="T: steps each escape attempt runs from the settled state "
                        "(default: 100, or the run's --episode-length if shorter)")
    _defaulted(g, d, [("--escape-random", int, "random policies per settled state")])
    g.add_argument("--no-escape-skills", dest="escape_skills", action="store_false",
                   help="do not try the agent's skills from the settled states (K x K rollouts)")
    _defaulted(g, d, [("--escape-batch", int, "rollouts per compiled batch in the escape tests"),
                      ("--thr-position", float, "escape: horizontal torso move (m)"),
                      ("--thr-height", float, "escape: torso height change (m)"),
                      ("--thr-orientation", float, "escape: torso rotation (rad)"),
                      ("--torso", int, "brax body index of the torso, x.pos[i] (0 = MuJoCo body 1)"),
                      ("--cell", float, "coverage cell size")])
    a("--quiet", action="store_true", help="no progress on stderr")
    return p


def main(argv=None):
    from jaxskills import cli_setup; cli_setup()  # XLA GPU defaults, quiet third-party start-up: before JAX starts
    args = vars(build_parser().parse_args(argv))
    run_dir = args.pop("run_dir")
    errs = check_options(args)
    if args["out"] and os.path.exists(args["out"]) and not os.path.isdir(args["out"]):
        errs.append(f"--out {args['out']}: a file, not a folder")
    if errs:
        for e in errs:
            print(f"error: {e}", file=sys.stderr)
        return 2
    from jaxskills.train.errors import ConfigError

    try:
        summary = make_report(run_dir, **args)
    except OSError as e:  # a path that cannot be written (read-only, full disk) or read
        msg = f"{e.filename}: {e.strerror}" if e.filename else str(e).splitlines()[0]
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except (RuntimeError, ConfigError) as e:
        print(f"error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    print(summary["page"], flush=True)  # alone on stdout, as the training commands' run dir
    return 0


if __name__ == "__main__":
    sys.exit(main())
