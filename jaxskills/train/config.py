"""Training configuration: one flat dataclass, presets, and validation before compilation.

Every field is a command-line flag of every experiment (`--num-envs`, `--total-steps`, ...).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Optional, Tuple

ALGOS = ("diayn", "vic", "valor", "proposal")  # more register in jaxskills.objectives.registry

# The seed paper's design axes (§III, §V) and the algorithms as presets of them
# (jaxskills.objectives.options explains each switch). A switch left at "auto" takes the --algo's value.
SAC_PASSES = ("auto", "one", "separate")
AXES = {"prior": ("uniform", "learned"), "duration": ("episode", "fixed", "learned"),
        "disc_input": ("state", "s0_sf", "trajectory"), "curriculum": ("none", "valor")}
ALGO_AXES = {
    "diayn": dict(prior="uniform", duration="episode", disc_input="state", curriculum="none"),
    "valor": dict(prior="uniform", duration="episode", disc_input="trajectory", curriculum="valor"),
    "vic": dict(prior="learned", duration="fixed", disc_input="s0_sf", curriculum="none"),
    "proposal": dict(prior="learned", duration="fixed", disc_input="state", curriculum="none"),
}

# Per-algorithm defaults beyond the switches (a flag given on the command line wins).
# VALOR's reward is log P_D(c|τ) alone (Achiam et al. 2018; REFERENCES §1), without the −log p(c)
# of the MI form that the other presets pay.
ALGO_DEFAULTS = {"valor": dict(add_log_p=False)}


def resolve_axes(cfg) -> dict:
    """The four switches of `cfg`, "auto" replaced by the --algo's preset (diayn's if none)."""
    pre = ALGO_AXES.get(cfg.algo, ALGO_AXES["diayn"])
    return {a: (pre[a] if getattr(cfg, a) == "auto" else getattr(cfg, a)) for a in AXES}


@dataclass
class Config:
    # what to run
    algo: str = "diayn"
    env: str = "halfcheetah"
    backend: str = "generalized"  # brax pipeline: mjx | generalized | positional | spring
    episode_length: int = 1000  # max path length (DIAYN: 1000)
    seed: int = 0
    num_seeds: int = 1  # train seeds seed .. seed+S-1 at once, vmapped inside one compiled step
    devices: int = 1  # split envs and batches over this many local devices (SPMD; 0: all of them)
    flat_params: Optional[bool] = None  # each network's parameters as one vector, one Adam kernel per network (default: on a GPU; off on the CPU, where it costs up to half the speed: the flat program loses the second core, PERFORMANCE "Session 6")
    overlap: bool = False  # updates sample the buffer before this iteration's env step is inserted, so the two run side by side on a GPU (the freshest num_envs rows are sampled one iteration later; off: the original order)
    interleave: Optional[bool] = False  # with --overlap: the env's physics substeps run inside the update loop, beside the updates (same numbers to float rounding; +11 % on an H200 under the default XLA flags, PERFORMANCE session 9; brax envs that pass the action straight to the physics). None (the `fast` preset): on where it can run, on a GPU with one device
    sac_pass: str = "auto"  # auto | one | separate: SAC's losses one by one (auto: on every backend; docs/PERFORMANCE.md batch 14) or in one forward/backward pass; same numbers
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
    add_log_p: bool = True  # reward includes −log p(z) (off by default for valor, whose reward is log P_D(c|τ), and for mountain_car)
    # option-discovery switches ("auto": the --algo's preset, see ALGO_AXES)
    prior: str = "auto"  # uniform | learned (p^C(Ω|s0), REINFORCE on r_I)
    duration: str = "auto"  # episode | fixed (--option-length) | learned (stop action, --max-option-length)
    disc_input: str = "auto"  # state: q(Ω|s) | s0_sf: q(Ω|s0,s_f) | trajectory: VALOR's decoder
    curriculum: str = "auto"  # none | valor (grow the active options K)
    option_length: int = 50  # duration=fixed: steps per option
    max_option_length: int = 100  # duration=learned: cap on an option's length
    prior_lr: float = 3e-4
    prior_entropy_coef: float = 0.0  # learned prior: extra entropy bonus β H(p^C(·|s0))
    traj_points: int = 10  # trajectory: N equally spaced state differences
    lstm_hidden: int = 64  # trajectory: decoder LSTM width (each direction)
    curriculum_k_init: int = 2  # valor curriculum: initial K
    curriculum_threshold: float = 0.86  # valor curriculum: grow K when E[log P_D] >= log(this)
    disc_passes: float = 0.0  # end-paid discriminator and learned prior: step only once --batch-size / this many new option ends have arrived since the last step, so each end row is trained on about this many times (VIC's Algorithm 1: once); 0: a step on every SAC update
    end_buffer_size: int = 0  # option-end rows kept for the end-paid discriminator and the prior; 0: auto (the newest max(64, 2 x num_envs); controller 10000)
    fixed_skill: int = 0  # algo=sac: the skill whose one-hot the policy sees (finetuning)
    skill_every: int = 0  # algo=sac: 0 holds --fixed-skill; k > 0 draws a uniformly random skill at every reset and every k steps instead (URLB's fine-tuning of skill agents, k = 50)
    reward_scale: float = 1.0  # algo=sac: multiplies the env's reward
    switch_every: int = 100  # algo=controller: the meta-policy picks a frozen skill every k steps
    meta_epsilon: float = 0.1  # algo=controller: ε of the ε-greedy meta-policy while training
    skills_from: str = ""  # finetune / controller: the skill run whose SAC networks the run starts from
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
             min_replay=10_000, log_every=512 * 200,
             overlap=True,  # updates beside the env step: +5–6 % on an H100 (PERFORMANCE session 7)
             interleave=None)  # physics substeps inside the update loop where it can run, on a GPU: +11 % (session 9)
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


def end_buffer_rows(cfg) -> int:
    """Option-end rows the objective keeps: --end-buffer-size, or where it is 0 (auto) the newest
    max(64, 2·num_envs), about each env's last two option ends: VIC's Algorithm 1 and VALOR's VPG
    are on-policy (q, the decoder and the prior's REINFORCE learn from the options just
    finished), and these rows are the off-policy stand-in. Over 10000 rows (every option of a
    short run) VALOR's decoder memorises them and its curriculum stalls, and VIC's prior is
    reinforced on options its old priors drew (docs/PERFORMANCE.md, session 21). The
    controller's meta-Q learns off-policy: max(10000, num_envs) segments."""
    if cfg.end_buffer_size:
        return cfg.end_buffer_size
    if cfg.algo == "controller":
        return max(10_000, cfg.num_envs)
    return max(64, 2 * cfg.num_envs)


def make_config(preset: str = "demo", env: str = "halfcheetah", **overrides) -> Config:
    if preset not in PRESETS:
        raise ValueError(f"--preset: unknown preset '{preset}'; choose one of: {', '.join(PRESETS)}")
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


def validate(cfg: Config) -> None:
    """Raise ValueError with one line per problem, naming the flag and the allowed range."""
    from jaxskills.envs import check_env_name
    from jaxskills.objectives.registry import algo_names

    errs = []

    def need(cond, msg):
        if not cond:
            errs.append(msg)

    _validate_types(cfg, need)
    if errs:  # the range checks below assume the right types
        raise ValueError("\n".join(errs))
    need(cfg.preset in PRESETS, f"--preset: unknown preset '{cfg.preset}'; choose one of: {', '.join(PRESETS)}")
    need(0 <= cfg.seed < 2**32, f"--seed must be in [0, 2^32), got {cfg.seed}")
    need(1 <= cfg.num_seeds <= 1024, f"--num-seeds must be in [1, 1024], got {cfg.num_seeds}")
    need(cfg.devices >= 0, f"--devices must be >= 0 (0: all local devices), got {cfg.devices}")
    if cfg.devices != 1:
        import jax

        nd = jax.local_device_count() if cfg.devices == 0 else cfg.devices
        need(nd <= jax.local_device_count(), f"--devices {cfg.devices}: only {jax.local_device_count()} local device(s)")
        need(cfg.num_envs % nd == 0 and cfg.batch_size % nd == 0,
             f"--devices {nd}: --num-envs ({cfg.num_envs}) and --batch-size ({cfg.batch_size}) must be multiples of it")
        need(cfg.num_seeds == 1, f"--devices {cfg.devices} with --num-seeds {cfg.num_seeds}: use one of them")
    need(cfg.overlap or not cfg.interleave, "--interleave needs --overlap (the updates must not wait for the env step)")
    need(cfg.sac_pass in SAC_PASSES, f"--sac-pass: unknown '{cfg.sac_pass}'; choose one of: {', '.join(SAC_PASSES)}")
    need(cfg.num_seeds == 1 or not cfg.skills_from,
         f"--num-seeds {cfg.num_seeds}: finetune / controller runs start from one skill run's networks; use --num-seeds 1")
    need(0 <= cfg.fixed_skill < max(cfg.num_skills, 1),
         f"--fixed-skill must be in [0, --num-skills ({cfg.num_skills})), got {cfg.fixed_skill}")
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
    need(cfg.min_replay <= cfg.total_steps,
         f"--min-replay ({cfg.min_replay}) must be <= --total-steps ({cfg.total_steps}): no update would run")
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
    need(cfg.skill_every >= 0, f"--skill-every must be >= 0 (0: hold --fixed-skill), got {cfg.skill_every}")
    need(cfg.switch_every >= 1, f"--switch-every must be >= 1 env steps, got {cfg.switch_every}")
    need(0 <= cfg.meta_epsilon <= 1, f"--meta-epsilon must be in [0, 1], got {cfg.meta_epsilon}")
    _validate_axes(cfg, need)
    if errs:
        raise ValueError("\n".join(errs))


def _validate_axes(cfg, need) -> None:
    """The option-discovery switches: allowed values and the combinations that make no sense."""
    for a, allowed in AXES.items():
        v = getattr(cfg, a)
        need(v == "auto" or v in allowed, f"--{a.replace('_', '-')}: unknown value '{v}'; choose one of: auto, {', '.join(allowed)}")
    if cfg.algo not in ALGO_AXES and all(getattr(cfg, a) == "auto" for a in AXES):
        return  # an objective outside the presets (e.g. algo=sac) ignores the switches
    ax = resolve_axes(cfg)
    if any(ax[a] not in AXES[a] for a in AXES):
        return
    T, d = cfg.episode_length, ax["duration"]
    need(not (ax["disc_input"] == "trajectory" and d != "episode"),
         f"--disc-input trajectory needs --duration episode (the decoder reads one episode-long trajectory), got chained options --duration {d}")
    need(not (d == "fixed" and not 1 <= cfg.option_length <= T),
         f"--duration fixed needs --option-length in [1, --episode-length ({T})], got {cfg.option_length}")
    need(not (d == "learned" and not 1 <= cfg.max_option_length <= T),
         f"--duration learned needs --max-option-length in [1, --episode-length ({T})], got {cfg.max_option_length}")
    need(not (ax["curriculum"] == "valor" and ax["prior"] != "uniform"),
         f"--curriculum valor needs --prior uniform (it grows the number of uniform options), got --prior {ax['prior']}")
    need(not (ax["curriculum"] == "valor" and not 1 <= cfg.curriculum_k_init <= cfg.num_skills),
         f"--curriculum-k-init must be in [1, --num-skills ({cfg.num_skills})], got {cfg.curriculum_k_init}")
    need(0 < cfg.curriculum_threshold < 1, f"--curriculum-threshold must be in (0, 1), got {cfg.curriculum_threshold}")
    need(not (ax["disc_input"] == "trajectory" and not 1 <= cfg.traj_points <= T),
         f"--disc-input trajectory needs --traj-points in [1, --episode-length ({T})], got {cfg.traj_points}")
    need(cfg.lstm_hidden >= 1, f"--lstm-hidden must be >= 1, got {cfg.lstm_hidden}")
    need(cfg.prior_lr > 0, f"--prior-lr must be > 0, got {cfg.prior_lr}")
    need(cfg.prior_entropy_coef >= 0, f"--prior-entropy-coef must be >= 0, got {cfg.prior_entropy_coef}")
    need(not (cfg.prior_entropy_coef > 0 and ax["prior"] != "learned"),
         f"--prior-entropy-coef ({cfg.prior_entropy_coef}) needs --prior learned, got --prior {ax['prior']}")
    need(cfg.end_buffer_size >= 0, f"--end-buffer-size must be >= 0 (0: auto), got {cfg.end_buffer_size}")
    need(cfg.disc_passes >= 0, f"--disc-passes must be >= 0 (0: a step on every update), got {cfg.disc_passes}")
    need(not (cfg.disc_passes > 0 and ax["disc_input"] == "state" and ax["prior"] != "learned"),
         f"--disc-passes ({cfg.disc_passes:g}) gates what trains on option-end rows (--disc-input s0_sf / trajectory, "
         f"--prior learned); got --disc-input state --prior {ax['prior']}")
    if ax["disc_input"] != "state" or ax["prior"] == "learned":
        need(end_buffer_rows(cfg) >= cfg.num_envs,
             f"--end-buffer-size ({cfg.end_buffer_size}) must be 0 (auto) or >= --num-envs ({cfg.num_envs})")


def _validate_types(cfg, need) -> None:
    """Every field has its declared type (int, float, bool, str, layer widths) and floats are finite."""
    import math
    import typing

    for f in dataclasses.fields(cfg):
        v, t, flag = getattr(cfg, f.name), typing.get_type_hints(Config)[f.name], "--" + f.name.replace("_", "-")
        if t is bool:
            need(isinstance(v, bool), f"{flag} must be true or false, got {v!r}")
        elif t == typing.Optional[bool]:
            need(v is None or isinstance(v, bool), f"{flag} must be true, false or unset, got {v!r}")
        elif t is int:
            need(isinstance(v, int) and not isinstance(v, bool), f"{flag} must be an integer, got {v!r}")
        elif t is float:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool)
            need(ok and math.isfinite(v), f"{flag} must be a finite number, got {v!r}")
        elif t is str:
            need(isinstance(v, str), f"{flag} must be a string, got {v!r}")
        else:  # layer widths
            need(isinstance(v, (tuple, list)) and all(isinstance(x, int) and not isinstance(x, bool) for x in v),
                 f"{flag} must be layer widths like 256,256, got {v!r}")


def resolve_auto(cfg: Config) -> Config:
    """cfg with its backend-dependent defaults made concrete (what config.json records, so a run
    is read back on any machine in the layout it was trained in): flat_params = not on the CPU."""
    if cfg.flat_params is None:
        import jax

        cfg = dataclasses.replace(cfg, flat_params=jax.default_backend() != "cpu")
    return cfg
