"""A trained run's skills from Python: `load_skills(RUN_DIR)`.

    skills = load_skills("runs/diayn_maze_demo_s0_...")
    a = skills.act(obs, skill=3)                   # the deterministic action of skill 3 at obs
    ep = skills.rollout(3)                         # one episode of skill 3 from a reset
    skills.render(3, "skill3.gif")                 # its frames (MuJoCo, or matplotlib drawings)

The newest usable checkpoint is read as `jaxskills.report` reads it (`analysis.report.load_run`:
read-only, against the config it was saved with); a `--num-seeds` run gives one seed's skills
(`seed_index`). The policy is the one the report and evaluation roll out: deterministic (the tanh
of the Gaussian's mean), fed obs ⊕ one-hot(skill) (⊕ the time left in the option where options
have a fixed length).
"""
from __future__ import annotations

import os

import numpy as np


class Skills:
    """The skill policy of one seed of a trained run, and its env (`env`: the base env, no time
    limit; `episode_length`: the run's)."""

    def __init__(self, run_dir, cfg, trainer, train_state, step):
        import jax

        self.run_dir, self.cfg, self.trainer, self.step = run_dir, cfg, trainer, int(step)
        self.state = train_state
        self.policy = train_state.sac.policy
        self.env = trainer.venv.env
        self.num_skills = int(trainer.objective.num_options)
        self.episode_length = int(cfg.episode_length)
        tr = trainer
        self._act = jax.jit(lambda p, o, z, t: tr.sac.act(
            p, tr.objective.policy_input(o, z, t), None, deterministic=True)[..., :tr.act_size])
        self._roller = None

    def __repr__(self):
        return (f"Skills({self.cfg.algo} on {self.cfg.env}, {self.num_skills} skills, env step "
                f"{self.step:,}, {self.run_dir})")

    def _skill(self, skill):
        z = np.asarray(skill, np.int32)
        if np.any((z < 0) | (z >= self.num_skills)):
            raise ValueError(f"skill {skill}: this run has skills 0..{self.num_skills - 1}")
        return z

    def act(self, obs, skill, t=0) -> np.ndarray:
        """Deterministic action(s) of `skill` at `obs`: obs [obs_size] or [n, obs_size]; skill and
        t (steps into the option; it matters only where options have a fixed length) an int or
        one per row. Returns [action_size] or [n, action_size]."""
        import jax.numpy as jnp

        obs = np.asarray(obs, np.float32)
        if obs.shape[-1:] != (self.trainer.obs_size,):
            raise ValueError(f"obs has shape {obs.shape}; this run's env ({self.cfg.env}) has "
                             f"observations of size {self.trainer.obs_size}")
        z = np.broadcast_to(self._skill(skill), obs.shape[:-1])
        t = np.broadcast_to(np.asarray(t, np.int32), obs.shape[:-1])
        return np.asarray(self._act(self.policy, jnp.asarray(obs), jnp.asarray(z), jnp.asarray(t)))

    def rollout(self, skill, steps: int | None = None, seed: int = 0) -> dict:
        """One deterministic episode of each skill in `skill` (an int or a list) from a reset,
        `steps` long (default: the run's episode length), as the report rolls them out: numpy
        arrays obs [n, T+1, obs], pos, x_vel, reward [n, T], valid [n, T] (before a termination),
        and for MuJoCo envs q (joint positions) and the torso's pose; n = 1 for an int."""
        import jax

        from jaxskills.analysis.rollout import Roller

        z = np.atleast_1d(self._skill(skill))
        self._roller = self._roller or Roller(self.trainer)
        rec, _ = self._roller.skills_from_reset(self.policy, z, jax.random.PRNGKey(int(seed)),
                                                int(steps or self.episode_length))
        return jax.tree.map(np.asarray, jax.device_get(rec))

    def frames(self, skill: int, n: int | None = 8, height: int = 240, width: int = 320,
               seed: int = 0, steps: int | None = None) -> np.ndarray:
        """uint8 frames [n, H, W, 3] of one skill's episode, evenly spread over it up to its end
        (n None: every state). MuJoCo envs are rendered offscreen, side-on (`analysis.render`),
        the others drawn with matplotlib (`analysis.frames`)."""
        from jaxskills.analysis.frames import frame_indices, skill_frames

        rec = self.rollout(int(skill), steps, seed)
        n_valid = int(rec["valid"][0].sum()) + 1  # s_0 and every state reached before an end
        idx = np.arange(n_valid) if n is None else frame_indices(n_valid, int(n))
        return skill_frames(self.env, rec, 0, idx, height, width, label=f"skill {int(skill)}")

    def render(self, skill: int, path: str, n: int | None = 8, fps: int = 20, **kw) -> str:
        """One skill's frames to `path`: a GIF (.gif: n frames, None: every step) or the paper's
        Fig. 1 row (.png). Returns the path."""
        from jaxskills.analysis import render

        fr = self.frames(skill, n, **kw)
        if str(path).endswith(".gif"):
            return render.save_gif(fr, path, fps)
        return render.skill_rows_figure([fr], path, len(fr), labels=[f"skill {int(skill)}"])


def load_skills(run_dir: str, seed_index: int = 0, log=None) -> Skills:
    """The skills of the newest usable checkpoint of `run_dir` (one seed of a --num-seeds run).

    Raises FileNotFoundError (not a run dir, no checkpoints) or RuntimeError (no checkpoint
    restores), each one line naming the path."""
    from jaxskills.analysis.report import load_run

    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"{run_dir}: no such run dir")
    cfg, tr, step, ts, _ = load_run(run_dir, log or (lambda m: None))
    if cfg.skills != "discrete":  # `Skills` indexes integer skills
        raise ValueError(f"{run_dir}: load_skills reads discrete skills; this run trained --skills {cfg.skills}")
    if not 0 <= int(seed_index) < cfg.num_seeds:
        raise ValueError(f"seed_index {seed_index}: {run_dir} trained {cfg.num_seeds} seed(s)")
    if cfg.num_seeds > 1:
        ts = tr.seed_state(ts, int(seed_index))
    return Skills(run_dir, cfg, tr, ts, step)
