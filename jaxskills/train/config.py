"""Training configuration: one flat dataclass, presets, and validation before compilation.

Every field is a command-line flag of every experiment (`--num-envs`, `--total-steps`, ...).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Optional, Tuple

from jaxskills.objectives.presets import (  # noqa: F401 (the config's names for them)
    ALGO_AXES, ALGO_DEFAULTS, AXES, METRIC_ALGOS, end_buffer_rows, resolve_axes)
from jaxskills.train.errors import ConfigError

SCHEDULES = ("serial", "overlap", "interleave", "auto")


def count(s: str) -> int:
    """A count from the command line: an integer, also in scientific notation (`1e5`, `2.5e6`);
    a value that is not a whole number (`1.5`, `1e-3`, `nan`) is refused (argparse's one line)."""
    import argparse
    from decimal import Decimal, InvalidOperation

    try:
        return int(s)
    except ValueError:
        pass
    try:
        d = Decimal(s.strip().replace("_", ""))
    except InvalidOperation:
        d = None
    if d is None or not d.is_finite() or d != d.to_integral_value():
        raise argparse.ArgumentTypeError(
            f"invalid int value: '{s}' (a whole number, e.g. 100000 or 1e5)")
    return int(d)


def _f(default, help: str):
    """A Config field with its --help text (`experiments.common` builds the flags from these)."""
    return field(default=default, metadata={"help": help})


@dataclass
class Config:
    # what to run
    algo: str = _f("diayn", "skill-discovery objective")
    env: str = _f("halfcheetah", "environment")
    backend: str = _f("generalized", "brax pipeline: mjx | generalized | positional | spring")
    episode_length: int = _f(1000, "max path length (DIAYN: 1000)")
    seed: int = _f(0, "PRNG seed")
    num_seeds: int = _f(1, "train seeds seed .. seed+S-1 at once, vmapped inside one compiled step")
    devices: int = _f(1,
        "split envs and batches over this many local devices (SPMD; 0: all of them)")
    flat_params: Optional[bool] = _f(None,
        "each network's parameters as one vector, one Adam kernel per network (default: on a "
        "GPU; off on the CPU, where it costs up to half the speed: the flat program loses the "
        "second core, docs/PERFORMANCE.md)")
    schedule: str = _f("serial",
        "serial | overlap | interleave | auto: an iteration's order. serial: env step, insert, "
        "updates (the original order). overlap: the updates sample the buffer "
        "before this step's rows, so a GPU runs them beside the env step (the freshest rows are"
        " sampled one iteration later; +5-6 % on an H100). interleave: overlap, "
        "and the env's physics substeps inside the update loop (same numbers as overlap to "
        "float rounding; +11 % on an H200; brax envs that pass the action straight to the "
        "physics). auto (the `fast` preset): interleave where it can run on one GPU, else "
        "overlap")
    # sizes
    num_envs: int = _f(1, "parallel environments")
    num_skills: int = _f(50,
        "number of skills (options); --skills continuous: the skills evaluated")
    skills: str = _f("discrete",
        "discrete | continuous: integer skills, or unit vectors z ~ N(0, I)/|.| of --skill-dim "
        "(metra, lsd, dads; sac and controller runs over such skills)")
    skill_dim: int = _f(0, "--skills continuous: the dimension D of z (0: 2)")
    total_steps: int = _f(10_000_000, "env steps (all envs together)")
    batch_size: int = _f(128, "SAC / discriminator minibatch")
    utd: float = _f(1.0, "gradient updates per env step (all envs together)")
    buffer_size: int = _f(1_000_000, "replay buffer rows")
    min_replay: int = _f(1000,
        "env steps collected before the first update (a compiled fill-up before the first "
        "logging interval)")
    random_steps: int = _f(0, "env steps with uniform random actions at the start")
    obs_norm_episodes: int = _f(0,
        "normalise every network's observation by a fixed per-dimension mean and std, measured "
        "once before training from this many 50-step episodes of uniform random actions, none "
        "ending early (METRA's Ant and HalfCheetah: 10000; envs/obs_norm.py); the run's "
        "config.json records them as --obs-mean / --obs-std. 0: none (unless those are given)")
    obs_mean: Tuple[float, ...] = _f((),
        "fixed observation mean, one number per dimension (empty: measured with "
        "--obs-norm-episodes, or no normalisation)")
    obs_std: Tuple[float, ...] = _f((), "fixed observation std, one number > 0 per dimension")
    # SAC (haarnoja/sac defaults as used by DIAYN)
    hidden: Tuple[int, ...] = _f((300, 300), "policy / Q layer widths, e.g. 256,256")
    lr: float = _f(3e-4, "SAC learning rate")
    gamma: float = _f(0.99, "discount")
    tau: float = _f(0.01, "target network update rate")
    alpha: float = _f(0.1, "SAC entropy temperature (initial value with --auto-alpha)")
    auto_alpha: bool = _f(False,
        "tune alpha to the target entropy --target-entropy-per-dim x |A| (on for metra, lsd)")
    target_entropy_per_dim: float = _f(-1.0,
        "--auto-alpha: the target entropy is this x the policy's action dimension |A|: -1 is "
        "SAC's -|A|, -0.5 METRA's -|A|/2 (the metra and lsd default); below log 2, a uniform "
        "action's entropy per dimension")
    # objective
    disc_hidden: Tuple[int, ...] = _f((300, 300), "discriminator layer widths")
    disc_lr: float = _f(3e-4, "discriminator learning rate")
    add_log_p: bool = _f(True,
        "reward includes −log p(z) (off by default for valor, whose reward is log P_D(c|τ), and"
        " for mountain_car)")
    # option-discovery switches ("auto": the --algo's preset, see ALGO_AXES)
    prior: str = _f("auto", "uniform | learned (p^C(Ω|s0), REINFORCE on r_I)")
    duration: str = _f("auto",
        "episode | fixed (--option-length) | learned (stop action, --max-option-length)")
    disc_input: str = _f("auto",
        "state: q(Ω|s) | s0_sf: q(Ω|s0,s_f) | trajectory: VALOR's decoder")
    curriculum: str = _f("auto", "none | valor (grow the active options K)")
    option_length: int = _f(50, "duration=fixed: steps per option")
    max_option_length: int = _f(100, "duration=learned: cap on an option's length")
    prior_lr: float = _f(3e-4, "learned prior: learning rate")
    prior_entropy_coef: float = _f(0.0, "learned prior: extra entropy bonus β H(p^C(·|s0))")
    traj_points: int = _f(10, "trajectory: N equally spaced state differences")
    lstm_hidden: int = _f(64, "trajectory: decoder LSTM width (each direction)")
    curriculum_k_init: int = _f(2, "valor curriculum: initial K")
    curriculum_threshold: float = _f(0.86, "valor curriculum: grow K when E[log P_D] >= log(this)")
    disc_passes: float = _f(0.0,
        "end-paid discriminator and learned prior: step only once --batch-size / this many new "
        "option ends have arrived since the last step, so each end row is trained on about this"
        " many times (VIC's Algorithm 1: once); 0: a step on every SAC update")
    end_buffer_size: int = _f(0,
        "option-end rows kept for the end-paid discriminator and the prior; 0: auto (the newest"
        " max(64, 2 x num_envs); controller 10000)")
    dual_lam: float = _f(30.0,
        "algo=metra: initial dual variable λ of the constraint ||φ(s')-φ(s)||² <= 1 "
        "(METRA: 30)")
    dual_slack: float = _f(1e-3,
        "algo=metra: slack ε; φ maximises r + λ min(ε, 1 - ||Δφ||²) (METRA: 1e-3)")
    dads_alternatives: int = _f(100,
        "algo=dads: L alternative skills drawn from the prior in the reward (DADS: 100)")
    fixed_skill: int = _f(0,
        "algo=sac: the skill whose one-hot the policy sees (finetuning); --skills continuous: "
        "the row of the evaluated skill vectors held")
    skill_vector: Tuple[float, ...] = _f((),
        "algo=sac, --skills continuous: the skill vector held, its --skill-dim components, e.g. "
        "0.6,0.8 (scaled to unit length, as the skills trained); empty: row --fixed-skill of the "
        "evaluated vectors (finetune: the best of them)")
    skill_every: int = _f(0,
        "algo=sac: 0 holds --fixed-skill; k > 0 draws a uniformly random skill at every reset and"
        " every k steps instead (URLB's fine-tuning of skill agents, k = 50)")
    reward_scale: float = _f(1.0, "algo=sac: multiplies the env's reward")
    switch_every: int = _f(100,
        "algo=controller: the meta-policy picks a frozen skill every k steps")
    meta_epsilon: float = _f(0.1, "algo=controller: ε of the ε-greedy meta-policy while training")
    skills_from: str = _f("",
        "finetune / controller: the skill run whose SAC networks the run starts from")
    # logging / evaluation
    log_every: int = _f(10_000, "env steps per compiled chunk (one host round-trip each)")
    eval_episodes: int = _f(1, "deterministic rollouts per skill at evaluation")
    preset: str = _f("demo", "hyper-parameter preset (sets the other defaults)")

    @property
    def updates_per_iter(self) -> float:
        return self.utd * self.num_envs


def _paper(env):
    """The original DIAYN hyper-parameters (docs/REFERENCES.md §1; the seed paper's §IV uses
    them too)."""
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
             min_replay=10_000, log_every=512 * 200,
             schedule="auto")  # the updates beside the env step (and its substeps, on a GPU)
    return p


def _demo(env):
    """A short but real run for a 2-core CPU (a few minutes): the default with no flags."""
    p = _paper(env)
    p.update(num_envs=32, batch_size=256, utd=0.125, total_steps=50_000, buffer_size=100_000,
             hidden=(256, 256), disc_hidden=(256, 256), min_replay=2_000, log_every=3_200,
             num_skills=10)
    return p


def _env_overrides(env):
    """Per-env settings that every preset shares (the envs' own time limits and conventions)."""
    if env == "mountain_car":  # gym's 999-step limit; the original DIAYN used add_p_z=False here
        return dict(episode_length=999, add_log_p=False)
    if env.startswith("maze_") or env == "point_maze":  # EDL: 50-step episodes, 10 skills
        return dict(episode_length=50, num_skills=10)
    if env.startswith("grid_") or env == "grid_world":
        return dict(episode_length=50, num_skills=10)
    return {}


def _with_env(preset_fn):
    def f(env):
        p = preset_fn(env)
        p.update(_env_overrides(env))
        return p

    f.__doc__ = preset_fn.__doc__
    return f


PRESETS = {"paper": _with_env(_paper), "fast": _with_env(_fast), "demo": _with_env(_demo)}


def make_config(preset: str = "demo", env: str = "halfcheetah", **overrides) -> Config:
    """The preset's values for env, the --algo's defaults, then `overrides` (None: the preset's)."""
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if preset not in PRESETS:
        raise ValueError(f"--preset: unknown preset '{preset}'; "
                         f"choose one of: {', '.join(PRESETS)}")
    vals = PRESETS[preset](env)
    vals.update(ALGO_DEFAULTS.get(overrides.get("algo") or "diayn", {}))
    vals.update({k: v for k, v in overrides.items() if v is not None})
    for a, v in ALGO_AXES.get(vals.get("algo", "diayn"), {}).items():  # show the preset's switches
        if vals.get(a, "auto") == "auto":
            vals[a] = v
    names = {f.name for f in dataclasses.fields(Config)}
    bad = sorted(set(vals) - names)
    if bad:
        raise ValueError(f"unknown config field(s): {', '.join(bad)}")
    return Config(env=env, preset=preset, **vals)


def config_dict(cfg: Config) -> dict:
    """cfg as config.json holds it (tuples as lists)."""
    import json

    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def planned_steps(cfg: Config) -> tuple[int, int]:
    """(env steps per logging interval, the env steps a run must reach): --total-steps rounded up
    to whole iterations of --num-envs (a fresh run also ends on a whole logging interval past the
    buffer's fill-up, so it may go beyond)."""
    n = max(cfg.num_envs, 1)
    return max(1, cfg.log_every // n) * n, -(-max(cfg.total_steps, 0) // n) * n


def validate(cfg: Config) -> None:
    """Raise ConfigError (a ValueError) with one line per problem, naming the flag and the allowed
    range. Runs once per run, where the config comes in: `train` (or whoever builds the Trainer
    it is given, as `transfer.WarmStart`), a study's planning."""
    from jaxskills.envs import check_env_name  # (both import jax, which the config does not need)
    from jaxskills.objectives.registry import algo_names

    errs = []

    def need(cond, msg):
        if not cond:
            errs.append(msg)

    _validate_types(cfg, need)
    if errs:  # the range checks below assume the right types
        raise ConfigError("\n".join(errs))
    need(cfg.preset in PRESETS,
         f"--preset: unknown preset '{cfg.preset}'; choose one of: {', '.join(PRESETS)}")
    need(0 <= cfg.seed < 2**32, f"--seed must be in [0, 2^32), got {cfg.seed}")
    need(1 <= cfg.num_seeds <= 1024, f"--num-seeds must be in [1, 1024], got {cfg.num_seeds}")
    need(cfg.devices >= 0, f"--devices must be >= 0 (0: all local devices), got {cfg.devices}")
    if cfg.devices != 1:
        import jax

        nd = jax.local_device_count() if cfg.devices == 0 else cfg.devices
        need(nd <= jax.local_device_count(),
             f"--devices {cfg.devices}: only {jax.local_device_count()} local device(s)")
        need(cfg.num_envs % nd == 0 and cfg.batch_size % nd == 0,
             f"--devices {nd}: --num-envs ({cfg.num_envs}) and --batch-size "
             f"({cfg.batch_size}) must be multiples of it")
        need(cfg.num_seeds == 1,
             f"--devices {cfg.devices} with --num-seeds {cfg.num_seeds}: use one of them")
    need(cfg.schedule in SCHEDULES,
         f"--schedule: unknown '{cfg.schedule}'; choose one of: {', '.join(SCHEDULES)}")
    need(cfg.num_seeds == 1 or not cfg.skills_from,
         f"--num-seeds {cfg.num_seeds}: finetune / controller runs start from one skill "
         "run's networks; use --num-seeds 1")
    need(0 <= cfg.fixed_skill < max(cfg.num_skills, 1),
         f"--fixed-skill must be in [0, --num-skills ({cfg.num_skills})), got {cfg.fixed_skill}")
    try:
        check_env_name(cfg.env, cfg.backend)
    except ValueError as e:
        errs.append(f"--env/--backend: {e}")
    need(cfg.algo in algo_names(),
         f"--algo: unknown algorithm '{cfg.algo}'; choose one of: {', '.join(algo_names())}")
    need(cfg.num_envs >= 1, f"--num-envs must be >= 1, got {cfg.num_envs}")
    need(cfg.num_skills >= 2, f"--num-skills must be >= 2, got {cfg.num_skills}")
    need(cfg.episode_length >= 1, f"--episode-length must be >= 1, got {cfg.episode_length}")
    need(cfg.total_steps >= 1, f"--total-steps must be >= 1, got {cfg.total_steps}")
    need(cfg.batch_size >= 1, f"--batch-size must be >= 1, got {cfg.batch_size}")
    need(cfg.buffer_size >= cfg.num_envs,
         f"--buffer-size must be >= --num-envs ({cfg.num_envs}), got {cfg.buffer_size}")
    need(cfg.batch_size <= cfg.buffer_size,
         f"--batch-size ({cfg.batch_size}) must be <= --buffer-size ({cfg.buffer_size})")
    need(cfg.min_replay >= cfg.batch_size,
         f"--min-replay ({cfg.min_replay}) must be >= --batch-size ({cfg.batch_size})")
    need(cfg.min_replay <= cfg.buffer_size,
         f"--min-replay ({cfg.min_replay}) must be <= --buffer-size ({cfg.buffer_size})")
    need(cfg.min_replay <= cfg.total_steps,
         f"--min-replay ({cfg.min_replay}) must be <= --total-steps ({cfg.total_steps}): no "
         "update would run")
    need(cfg.utd > 0, f"--utd must be > 0, got {cfg.utd}")
    if cfg.utd > 0 and cfg.num_envs >= 1:
        u = cfg.updates_per_iter
        ok = (u >= 1 and abs(u - round(u)) < 1e-6) or (u < 1 and abs(1 / u - round(1 / u)) < 1e-6)
        need(ok,
             f"--utd x --num-envs = {u:g} updates per iteration: must be a whole number, or "
             "1/whole")
    need(0 < cfg.gamma <= 1, f"--gamma must be in (0, 1], got {cfg.gamma}")
    need(0 < cfg.tau <= 1, f"--tau must be in (0, 1], got {cfg.tau}")
    need(cfg.alpha > 0, f"--alpha must be > 0, got {cfg.alpha}")
    need(cfg.target_entropy_per_dim < math.log(2),
         f"--target-entropy-per-dim must be < log 2 = {math.log(2):.4f} (no tanh-squashed policy "
         f"has more entropy per action dimension), got {cfg.target_entropy_per_dim}")
    te_default = ALGO_DEFAULTS.get(cfg.algo, {}).get("target_entropy_per_dim", -1.0)
    need(cfg.auto_alpha or cfg.target_entropy_per_dim == te_default,
         f"--target-entropy-per-dim {cfg.target_entropy_per_dim:g} is auto-alpha's target: give "
         f"--auto-alpha too (without it alpha stays at --alpha {cfg.alpha:g})")
    for name in ("lr", "disc_lr"):
        need(getattr(cfg, name) > 0,
             f"--{name.replace('_', '-')} must be > 0, got {getattr(cfg, name)}")
    for name in ("hidden", "disc_hidden"):
        h = getattr(cfg, name)
        need(len(h) >= 1 and all(int(x) >= 1 for x in h),
             f"--{name.replace('_', '-')} must be positive layer widths, got {h}")
    need(cfg.random_steps >= 0, f"--random-steps must be >= 0, got {cfg.random_steps}")
    need(cfg.obs_norm_episodes >= 0,
         "--obs-norm-episodes must be >= 0 (0: no measured normalisation), got "
         f"{cfg.obs_norm_episodes}")
    need(len(cfg.obs_mean) == len(cfg.obs_std),
         f"--obs-mean and --obs-std need one number per observation dimension each, got "
         f"{len(cfg.obs_mean)} and {len(cfg.obs_std)}")
    need(all(x > 0 for x in cfg.obs_std),
         f"--obs-std must be > 0 in every dimension, got {cfg.obs_std}")
    need(cfg.log_every >= cfg.num_envs,
         f"--log-every ({cfg.log_every}) must be >= --num-envs ({cfg.num_envs})")
    need(cfg.eval_episodes >= 1, f"--eval-episodes must be >= 1, got {cfg.eval_episodes}")
    need(cfg.skill_every >= 0,
         f"--skill-every must be >= 0 (0: hold --fixed-skill), got {cfg.skill_every}")
    need(cfg.switch_every >= 1, f"--switch-every must be >= 1 env steps, got {cfg.switch_every}")
    need(0 <= cfg.meta_epsilon <= 1, f"--meta-epsilon must be in [0, 1], got {cfg.meta_epsilon}")
    need(cfg.dual_lam > 0, f"--dual-lam must be > 0, got {cfg.dual_lam}")
    need(cfg.dual_slack > 0, f"--dual-slack must be > 0, got {cfg.dual_slack}")
    need(cfg.dads_alternatives >= 1,
         f"--dads-alternatives must be >= 1, got {cfg.dads_alternatives}")
    need(cfg.skills in ("discrete", "continuous"),
         f"--skills: unknown '{cfg.skills}'; choose one of: discrete, continuous")
    need(not (cfg.skills == "continuous" and cfg.algo not in CONTINUOUS_ALGOS),
         f"--skills continuous: --algo {cfg.algo} takes discrete skills only "
         "(continuous: metra, lsd, dads)")
    _validate_skill_vector(cfg, need)
    need(cfg.skill_dim >= 0, f"--skill-dim must be >= 0 (0: 2), got {cfg.skill_dim}")
    need(not (cfg.skill_dim and cfg.skills == "discrete"),
         f"--skill-dim {cfg.skill_dim} needs --skills continuous (discrete: D = --num-skills)")
    if cfg.algo in METRIC_ALGOS:
        given = [a for a in AXES if getattr(cfg, a) != "auto"]
        flags = ", ".join("--" + a.replace("_", "-") for a in given)
        need(not given, f"--algo {cfg.algo} takes none of the option switches (one skill an "
             f"episode, no discriminator q); got {flags}")
    else:
        _validate_axes(cfg, need)
    if errs:
        raise ConfigError("\n".join(errs))


# the algorithms that take --skills continuous: the objectives that learn such skills, and those
# that use a continuous run's skills (finetuning, the controller)
CONTINUOUS_ALGOS = ("metra", "lsd", "dads", "sac", "controller")


def _validate_skill_vector(cfg, need) -> None:
    """--skill-vector: a held continuous skill of --skill-dim finite components, not all zero."""
    v = cfg.skill_vector
    if not v:
        return
    import math

    d = cfg.skill_dim or 2
    need(cfg.algo == "sac" and cfg.skills == "continuous",
         "--skill-vector is the skill an --algo sac run holds over --skills continuous; got "
         f"--algo {cfg.algo} --skills {cfg.skills}")
    need(len(v) == d, f"--skill-vector has {len(v)} components; --skill-dim is {d}")
    need(cfg.skill_every == 0,
         f"--skill-vector holds one skill; --skill-every {cfg.skill_every} draws random ones: "
         "give one of them")
    need(any(x != 0 for x in v) and all(math.isfinite(x) for x in v),
         f"--skill-vector must be finite and not all zero (it is scaled to unit length), got "
         f"{','.join(map(str, v))}")


def _validate_axes(cfg, need) -> None:
    """The option-discovery switches: allowed values and the combinations that make no sense."""
    for a, allowed in AXES.items():
        v = getattr(cfg, a)
        need(v == "auto" or v in allowed, f"--{a.replace('_', '-')}: unknown value '{v}'; "
             f"choose one of: auto, {', '.join(allowed)}")
    if cfg.algo not in ALGO_AXES and all(getattr(cfg, a) == "auto" for a in AXES):
        return  # an objective outside the presets (e.g. algo=sac) ignores the switches
    ax = resolve_axes(cfg)
    if any(ax[a] not in AXES[a] for a in AXES):
        return
    T, d = cfg.episode_length, ax["duration"]
    need(not (ax["disc_input"] == "trajectory" and d != "episode"),
         "--disc-input trajectory needs --duration episode (the decoder reads one "
         f"episode-long trajectory), got chained options --duration {d}")
    need(not (d == "fixed" and not 1 <= cfg.option_length <= T),
         f"--duration fixed needs --option-length in [1, --episode-length ({T})], got "
         f"{cfg.option_length}")
    need(not (d == "learned" and not 1 <= cfg.max_option_length <= T),
         f"--duration learned needs --max-option-length in [1, --episode-length ({T})], got "
         f"{cfg.max_option_length}")
    need(not (ax["curriculum"] == "valor" and ax["prior"] != "uniform"),
         "--curriculum valor needs --prior uniform (it grows the number of uniform "
         f"options), got --prior {ax['prior']}")
    need(not (ax["curriculum"] == "valor" and not 1 <= cfg.curriculum_k_init <= cfg.num_skills),
         f"--curriculum-k-init must be in [1, --num-skills ({cfg.num_skills})], got "
         f"{cfg.curriculum_k_init}")
    need(0 < cfg.curriculum_threshold < 1,
         f"--curriculum-threshold must be in (0, 1), got {cfg.curriculum_threshold}")
    need(not (ax["disc_input"] == "trajectory" and not 1 <= cfg.traj_points <= T),
         f"--disc-input trajectory needs --traj-points in [1, --episode-length ({T})], got "
         f"{cfg.traj_points}")
    need(cfg.lstm_hidden >= 1, f"--lstm-hidden must be >= 1, got {cfg.lstm_hidden}")
    need(cfg.prior_lr > 0, f"--prior-lr must be > 0, got {cfg.prior_lr}")
    need(cfg.prior_entropy_coef >= 0,
         f"--prior-entropy-coef must be >= 0, got {cfg.prior_entropy_coef}")
    need(not (cfg.prior_entropy_coef > 0 and ax["prior"] != "learned"),
         f"--prior-entropy-coef ({cfg.prior_entropy_coef}) needs --prior learned, got "
         f"--prior {ax['prior']}")
    need(cfg.end_buffer_size >= 0,
         f"--end-buffer-size must be >= 0 (0: auto), got {cfg.end_buffer_size}")
    need(cfg.disc_passes >= 0,
         f"--disc-passes must be >= 0 (0: a step on every update), got {cfg.disc_passes}")
    need(not (cfg.disc_passes > 0 and ax["disc_input"] == "state" and ax["prior"] != "learned"),
         f"--disc-passes ({cfg.disc_passes:g}) gates what trains on option-end rows "
         "(--disc-input s0_sf / trajectory, "
         f"--prior learned); got --disc-input state --prior {ax['prior']}")
    if ax["disc_input"] != "state" or ax["prior"] == "learned":
        need(end_buffer_rows(cfg) >= cfg.num_envs,
             f"--end-buffer-size ({cfg.end_buffer_size}) must be 0 (auto) or >= --num-envs "
             f"({cfg.num_envs})")


def _validate_types(cfg, need) -> None:
    """Every field has its declared type (int, float, bool, str, layer widths); floats finite."""
    import math
    import typing

    for f in dataclasses.fields(cfg):
        v, t = getattr(cfg, f.name), typing.get_type_hints(Config)[f.name]
        flag = "--" + f.name.replace("_", "-")
        if t is bool:
            need(isinstance(v, bool), f"{flag} must be true or false, got {v!r}")
        elif t == typing.Optional[bool]:
            need(v is None or isinstance(v, bool),
                 f"{flag} must be true, false or unset, got {v!r}")
        elif t is int:
            need(isinstance(v, int) and not isinstance(v, bool),
                 f"{flag} must be an integer, got {v!r}")
        elif t is float:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool)
            need(ok and math.isfinite(v), f"{flag} must be a finite number, got {v!r}")
        elif t is str:
            need(isinstance(v, str), f"{flag} must be a string, got {v!r}")
        elif t == Tuple[float, ...]:  # one number per dimension
            num = lambda x: (isinstance(x, (int, float)) and not isinstance(x, bool)  # noqa: E731
                             and math.isfinite(x))
            nums = isinstance(v, (tuple, list)) and all(num(x) for x in v)
            need(nums, f"{flag} must be finite numbers like 0.5,-1.2, got {v!r}")
        else:  # layer widths
            widths = all(isinstance(x, int) and not isinstance(x, bool) for x in v) \
                if isinstance(v, (tuple, list)) else False
            need(widths,
                 f"{flag} must be layer widths like 256,256, got {v!r}")


def resolve_auto(cfg: Config) -> Config:
    """cfg with its backend-dependent defaults made concrete (what config.json records, so a run
    is read back on any machine in the layout it was trained in): flat_params = not on the CPU."""
    if cfg.flat_params is None:
        import jax

        cfg = dataclasses.replace(cfg, flat_params=jax.default_backend() != "cpu")
    return cfg
