"""A run's training program, built from its Config: what the host loop, the report, finetuning
and the benchmarks hold.

`Trainer` makes the parts (env, SAC, objective) and the sizes into the step's static `Spec`
(`step.py`: the iteration, the fill-up and the logging interval as pure functions of one seed on
one device), and jits those programs for the run's seeds and devices (`layout.py`); evaluation
rollouts are `evaluate.py`'s. State lives in `TrainState`. `--schedule auto` resolves here:
interleave where it can run on one GPU, else overlap.
"""
from __future__ import annotations

import dataclasses
import os
from functools import cached_property, partial

import jax

from jaxskills.envs import VecEnv, make_env
from jaxskills.envs.obs_norm import NormalizedObs, random_rollout_stats
from jaxskills.objectives.registry import make_objective
from jaxskills.rl.sac import SAC, SACConfig
from jaxskills.train import evaluate, step
from jaxskills.train.checkpoint import restore_read_only
from jaxskills.train.config import Config, resolve_auto
from jaxskills.train.layout import Layout
from jaxskills.train.rundir import load_config, reading_config
from jaxskills.train.step import TrainState, Tuning

__all__ = ["Trainer", "TrainState", "Tuning"]


def normalised_obs(venv: VecEnv, cfg: Config):
    """(venv, cfg) with fixed observation statistics applied (envs/obs_norm.py): cfg's --obs-mean /
    --obs-std, or, with --obs-norm-episodes and none given, measured here from random rollouts and
    put into cfg. Unchanged where neither is set."""
    if not cfg.obs_mean and cfg.obs_norm_episodes:
        mean, std = random_rollout_stats(venv.env, cfg.obs_norm_episodes)
        cfg = dataclasses.replace(cfg, obs_mean=tuple(map(float, mean)), obs_std=tuple(map(float, std)))
    if not cfg.obs_mean:
        return venv, cfg
    if len(cfg.obs_mean) != venv.observation_size:
        raise ValueError(f"--obs-mean / --obs-std: {len(cfg.obs_mean)} numbers each, but {cfg.env}'s "
                         f"observation has {venv.observation_size} dimensions")
    return VecEnv(NormalizedObs(venv.env, cfg.obs_mean, cfg.obs_std), venv.num_envs, venv.episode_length), cfg


class Trainer:
    """Static description of a run (env, learner, objective, sizes, layout); state lives in `TrainState`."""

    def __init__(self, cfg: Config, tuning: Tuning = Tuning()):
        cfg = resolve_auto(cfg)  # cfg validated by the caller (`train`)
        self.cfg, self.tuning = cfg, tuning
        # --- the parts
        self.venv = make_env(cfg.env, cfg.backend, cfg.episode_length, cfg.num_envs)
        self.venv, cfg = normalised_obs(self.venv, cfg)
        self.cfg = cfg  # with the observation statistics it measured, which config.json records
        self.obs_size = self.venv.observation_size
        self.act_size = self.venv.action_size
        self.objective = make_objective(cfg, self.obs_size)
        # the policy may output more than the env's actions (a learned stop decision)
        sac_act = self.act_size + self.objective.extra_action_size
        sc = SACConfig(tuple(cfg.hidden), cfg.lr, cfg.gamma, cfg.tau, cfg.alpha, cfg.auto_alpha,
                       target_entropy=cfg.target_entropy_per_dim * sac_act)
        self.sac = SAC(sc, self.objective.policy_input_size, sac_act, flat=cfg.flat_params)
        disc = getattr(self.objective, "disc", None)
        if disc is not None:  # one parameter vector per network (one Adam kernel each)
            disc.flat = cfg.flat_params
        # --- the sizes
        u = cfg.updates_per_iter
        self.updates_per_iter = int(round(u)) if u >= 1 else 1
        self.update_every = 1 if u >= 1 else int(round(1 / u))
        cpu = jax.default_backend() == "cpu"
        self.update_unroll = tuning.update_unroll or (1 if cpu else 2)
        n = cfg.num_envs
        self.iters_per_chunk = max(1, cfg.log_every // n)
        self.total_iters = -(-cfg.total_steps // n)
        # a multiple of num_envs, so every insert is one contiguous in-place slice
        self.buffer_capacity = max(n, cfg.buffer_size // n * n)
        # rows before the first update: min_replay, or all the buffer holds if rounding made it smaller
        self.min_rows = min(cfg.min_replay, self.buffer_capacity)
        # --- the seeds and devices, and the step (its schedule from what the step can run here)
        self.layout = Layout(cfg.num_seeds, cfg.seed, n, cfg.devices, self.init)
        self.spec = step.Spec(self.venv, self.sac, self.objective, cfg.schedule, cfg.batch_size,
                              self.updates_per_iter, self.update_every, self.update_unroll, self.buffer_capacity,
                              self.min_rows, self.iters_per_chunk, cfg.random_steps, tuning, self.layout.split_rows)
        self.schedule = self._resolve_schedule(cfg.schedule, cpu)
        self.spec = dataclasses.replace(self.spec, schedule=self.schedule)
        self.fill_iters = self.spec.fill_iters
        # training intervals of a fresh run: past the fill, to total_steps (at least one)
        self.num_chunks = max(1, -(-(self.total_iters - self.fill_iters) // self.iters_per_chunk))
        # --- the programs of one seed on one device (`train_chunk` / `train_fill`: the run's layout)
        self.chunk = jax.jit(partial(step.chunk, self.spec), donate_argnums=0)
        self.fill = jax.jit(partial(step.fill, self.spec), donate_argnums=0)

    def _resolve_schedule(self, schedule: str, cpu: bool) -> str:
        if schedule == "auto":  # the `fast` preset: interleave where it can, on one GPU (no mesh)
            return "interleave" if not cpu and self.layout.mesh is None and not self.interleave_problems() else "overlap"
        if schedule == "interleave":
            why = self.interleave_problems()
            if why:
                raise ValueError("--schedule interleave can't run here: " + "; ".join(why))
        return schedule

    def interleave_problems(self) -> list:
        """Why `--schedule interleave` can't run here (empty: it can), each with the numbers
        involved: an env that steps in substeps, at least one update per substep besides the
        first, and the iteration's batches drawn at once."""
        S, U = self.venv.n_substeps, self.updates_per_iter
        out = []
        if S < 1:
            out.append(f"{self.cfg.env} ({self.cfg.backend}) has 0 physics substeps (it must step in substeps: "
                       "brax envs that pass the action straight to the physics)")
        elif U - 1 < S:
            out.append(f"its {S} physics substeps need >= {S + 1} updates per iteration (one per substep besides "
                       f"the first), here {U} (num_envs x utd = {self.cfg.num_envs} x {self.cfg.utd:g})")
        buf = jax.eval_shape(partial(step.init, self.spec), jax.random.PRNGKey(0)).buffer
        if step.update_block(self.spec, buf) != U:
            out.append(f"the iteration's {U} batches must be drawn at once, and they take more than the "
                       f"{self.tuning.presample_floats:,}-float limit (a smaller --batch-size or fewer updates "
                       "per iteration)")
        return out

    def needs_fill(self, ts: TrainState) -> bool:
        """Whether ts's buffer holds too few rows for a training iteration (a fresh state, or one
        restored without its buffer), so that `fill` must run first."""
        return int(ts.buffer.size) + self.spec.ahead < self.min_rows

    @property
    def steps_per_chunk(self) -> int:
        return self.iters_per_chunk * self.cfg.num_envs

    # --- state: one seed (`init`), or the run's seeds on its devices (`layout`) ---------------
    def init(self, seed: int | None = None) -> TrainState:
        """One seed's fresh state (--seed by default)."""
        seed = self.cfg.seed if seed is None else seed
        return self._init(jax.random.PRNGKey(seed))

    @cached_property
    def _init(self):
        return jax.jit(partial(step.init, self.spec))

    @property
    def seeds(self) -> list:
        """The seeds this run trains: --seed, --seed + 1, ..., --seed + --num-seeds − 1."""
        return self.layout.seeds

    def init_state(self, seed: int | None = None) -> TrainState:
        """The run's fresh state: one seed, or `seeds` stacked (--num-seeds > 1), placed on the
        devices (--devices > 1: envs split across them). `seed` replaces --seed."""
        return self.layout.fresh(self.cfg.seed if seed is None else seed)

    def state_template(self):
        """Shapes and dtypes of `init_state()` (for restoring a checkpoint; nothing allocated)."""
        return self.layout.template()

    def seed_state(self, ts: TrainState, i: int = 0) -> TrainState:
        """Seed i's own TrainState out of a stacked one (identity for a single-seed run)."""
        return self.layout.seed_state(ts, i)

    # --- the compiled programs for the run's layout -------------------------------------------
    @cached_property
    def train_chunk(self):
        """The jitted (donating) `chunk` for `init_state()`'s layout (stacked seeds, or sharded
        over devices): state → (state, the interval's metrics)."""
        return self.chunk if self.layout.trivial else self.layout.jit(partial(step.chunk, self.spec))

    @cached_property
    def train_fill(self):
        """The jitted (donating) `fill` for `init_state()`'s layout: state → (state, finite)."""
        return self.fill if self.layout.trivial else self.layout.jit(partial(step.fill, self.spec))

    @cached_property
    def chunk_seeds(self):
        """`chunk` for any number of seeds stacked by `layout.init_seeds`; metrics get a leading seed axis."""
        return self.layout.jit_seeds(partial(step.chunk, self.spec))

    @cached_property
    def fill_seeds(self):
        """`fill` for any number of seeds stacked by `layout.init_seeds`."""
        return self.layout.jit_seeds(partial(step.fill, self.spec))

    # --- evaluation (evaluate.py) -------------------------------------------------------------
    def evaluate(self, ts: TrainState, key=None, episodes: int | None = None, metrics=None):
        """`evaluate.evaluate` of one seed's ts: every option for `episodes` (--eval-episodes)
        deterministic episodes from `key` (PRNGKey(--seed + 1)); numbers per option. metrics: the
        caller's own evaluation metrics, `metrics(env, rollout) -> dict` of arrays, computed inside
        the same compiled call (e.g. `envs.coverage.position_metrics`)."""
        episodes = episodes or self.cfg.eval_episodes
        key = jax.random.PRNGKey(self.cfg.seed + 1) if key is None else key
        return self._evaluate(ts.sac.policy, episodes, ts.obj, key, metrics)

    @cached_property
    def _evaluate(self):
        return jax.jit(partial(evaluate.evaluate, self.spec), static_argnums=(1, 4))


def read_newest(run_dir: str, saved: dict | None = None, log=None):
    """(cfg, trainer, got) for reading the run in `run_dir` on this machine: its Config (as
    config.json says), a one-device Trainer of it, and `got` = (step, TrainState, metadata) of the
    newest checkpoint that restores against that Trainer's shapes, or None. `saved`: the config as
    written, which a checkpoint is compared with (`restore_read_only`). Nothing is allocated or
    written; a run trained over several devices reads the same (`reading_config`)."""
    cfg = load_config(run_dir)
    tr = Trainer(reading_config(cfg))
    got = restore_read_only(os.path.join(run_dir, "checkpoints"), tr.state_template(), saved, log=log)
    return cfg, tr, got
