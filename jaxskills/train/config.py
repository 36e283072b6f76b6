"""Training configuration: one flat dataclass, presets, and validation before compilation.

Every field is a command-line flag of every experiment (`--num-envs`, `--total-steps`, ...).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Tuple

ALGOS = ("diayn",)  # grown by objectives that register (see jaxskills.objectives.registry)


@dataclass
class Config:
    # what to run
    algo: str = "diayn"
    env: str = "halfcheetah"
    backend: str = "generalized"  # brax pipeline: mjx | generalized | positional | spring
    episode_length: int = 1000  # max path length (DIAYN: 1000)
    seed: int = 0
    # sizes
    num_envs: int = 1
    num_skills: int = 50
    total_steps: int = 10_000_000  # env steps (all envs together)
    batch_size: int = 128
    utd: float = 1.0  # gradient updates per env step (all envs together)
    buffer_size: int = 1_000_000
    min_replay: int = 1000  # env steps collected before the first update
    random_steps: int = 0  # env steps with uniform random actions at the start
    # SAC (haarnoja/sac defaults as used by DIAYN)
    hidden: Tuple[int, ...] = (300, 300)
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.01
    alpha: float = 0.1
    auto_alpha: bool = False
    # objective
    disc_hidden: Tuple[int, ...] = (300, 300)
    disc_lr: float = 3e-4
    add_log_p: bool = True  # reward includes −log p(z)
    # logging / evaluation
    log_every: int = 10_000  # env steps per compiled chunk (one host round-trip each)
    eval_episodes: int = 1  # deterministic rollouts per skill at evaluation
    preset: str = "demo"

    @property
    def updates_per_iter(self) -> float:
        return self.utd * self.num_envs


def _paper(env):
    """The original DIAYN hyper-parameters (REFERENCES §1; seed paper §IV replicates them)."""
    big = env in ("halfcheetah",)
    steps = {"inverted_pendulum": 1_000_000, "mountain_car": 1_000_000, "humanoid": 20_000_000}
    return dict(num_envs=1, num_skills=50, batch_size=128, utd=1.0, lr=3e-4, disc_lr=3e-4,
                gamma=0.99, tau=0.01, alpha=0.1, auto_alpha=False, hidden=(300, 300),
                disc_hidden=(300, 300), episode_length=1000,
                buffer_size=10_000_000 if big else 1_000_000,
                total_steps=steps.get(env, 10_000_000), min_replay=1000, log_every=10_000)


def _fast(env):
    """Accelerator preset: many envs, bigger batch, lower UTD (README explains)."""
    p = _paper(env)
    p.update(num_envs=512, batch_size=512, utd=0.125, buffer_size=1_000_000,
             min_replay=10_000, log_every=512 * 200)
    return p


def _demo(env):
    """A short but real run for a 2-core CPU (a few minutes): the default with no flags."""
    p = _paper(env)
    p.update(num_envs=16, batch_size=256, utd=0.25, total_steps=100_000, buffer_size=100_000,
             hidden=(256, 256), disc_hidden=(256, 256), min_replay=2_000, log_every=5_000,
             num_skills=10)
    return p


PRESETS = {"paper": _paper, "fast": _fast, "demo": _demo}


def make_config(preset: str = "demo", env: str = "halfcheetah", **overrides) -> Config:
    if preset not in PRESETS:
        raise ValueError(f"--preset: unknown preset '{preset}'; choose one of: {', '.join(PRESETS)}")
    vals = PRESETS[preset](env)
    vals.update({k: v for k, v in overrides.items() if v is not None})
    names = {f.name for f in dataclasses.fields(Config)}
    bad = sorted(set(vals) - names)
    if bad:
        raise ValueError(f"unknown config field(s): {', '.join(bad)}")
    return Config(env=env, preset=preset, **vals)


def validate(cfg: Config) -> None:
    """Raise ValueError with one line per problem, naming the flag and the allowed range."""
    from jaxskills.envs import check_env_name
    from jaxskills.objectives.registry import algo_names

    errs = []

    def need(cond, msg):
        if not cond:
            errs.append(msg)

    try:
        check_env_name(cfg.env, cfg.backend)
    except ValueError as e:
        errs.append(f"--env/--backend: {e}")
    need(cfg.algo in algo_names(), f"--algo: unknown algorithm '{cfg.algo}'; choose one of: {', '.join(algo_names())}")
    need(cfg.num_envs >= 1, f"--num-envs must be >= 1, got {cfg.num_envs}")
    need(cfg.num_skills >= 2, f"--num-skills must be >= 2, got {cfg.num_skills}")
    need(cfg.episode_length >= 1, f"--episode-length must be >= 1, got {cfg.episode_length}")
    need(cfg.total_steps >= 1, f"--total-steps must be >= 1, got {cfg.total_steps}")
    need(cfg.batch_size >= 1, f"--batch-size must be >= 1, got {cfg.batch_size}")
    need(cfg.buffer_size >= cfg.num_envs, f"--buffer-size must be >= --num-envs ({cfg.num_envs}), got {cfg.buffer_size}")
    need(cfg.batch_size <= cfg.buffer_size, f"--batch-size ({cfg.batch_size}) must be <= --buffer-size ({cfg.buffer_size})")
    need(cfg.min_replay >= cfg.batch_size, f"--min-replay ({cfg.min_replay}) must be >= --batch-size ({cfg.batch_size})")
    need(cfg.min_replay <= cfg.buffer_size, f"--min-replay ({cfg.min_replay}) must be <= --buffer-size ({cfg.buffer_size})")
    need(cfg.utd > 0, f"--utd must be > 0, got {cfg.utd}")
    if cfg.utd > 0 and cfg.num_envs >= 1:
        u = cfg.updates_per_iter
        ok = (u >= 1 and abs(u - round(u)) < 1e-6) or (u < 1 and abs(1 / u - round(1 / u)) < 1e-6)
        need(ok, f"--utd x --num-envs = {u:g} updates per iteration: must be a whole number, or 1/whole")
    need(0 < cfg.gamma <= 1, f"--gamma must be in (0, 1], got {cfg.gamma}")
    need(0 < cfg.tau <= 1, f"--tau must be in (0, 1], got {cfg.tau}")
    need(cfg.alpha > 0, f"--alpha must be > 0, got {cfg.alpha}")
    for name in ("lr", "disc_lr"):
        need(getattr(cfg, name) > 0, f"--{name.replace('_', '-')} must be > 0, got {getattr(cfg, name)}")
    for name in ("hidden", "disc_hidden"):
        h = getattr(cfg, name)
        need(len(h) >= 1 and all(int(x) >= 1 for x in h), f"--{name.replace('_', '-')} must be positive layer widths, got {h}")
    need(cfg.random_steps >= 0, f"--random-steps must be >= 0, got {cfg.random_steps}")
    need(cfg.log_every >= cfg.num_envs, f"--log-every ({cfg.log_every}) must be >= --num-envs ({cfg.num_envs})")
    need(cfg.eval_episodes >= 1, f"--eval-episodes must be >= 1, got {cfg.eval_episodes}")
    if errs:
        raise ValueError("\n".join(errs))
