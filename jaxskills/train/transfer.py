"""Put learned skills to work: finetune the best skill on the env's reward, or train a
controller that switches between the frozen skills. Both are ordinary runs of the fused trainer
(`train`: same run dir, checkpoints and resume), whose fresh state starts from the skill run's SAC
networks (`WarmStart`); the run's config.json names that run in `skills_from`.

- `finetune`: every skill is rolled out deterministically on the target env (the trainer's
  vmapped `evaluate`), the best by the env's own return is fixed (`algo=sac`, `fixed_skill`; over
  a continuous skill space the best of the K evaluated skill vectors, or the vector given as
  `skill_vector`, which is then held without a choice), and
  SAC goes on from that skill's policy, critics and target critics. Optimiser state and α start
  fresh: the Adam moments belong to the intrinsic reward's losses, and a fresh Adam's bias-corrected
  first steps are well scaled for the new one. The replay buffer starts empty (the skill run's rows
  are mostly other skills'). With `baseline`, SAC from scratch with the same config, seed and budget
  runs in `<run>/baseline/` and `comparison.json` compares the two (`analysis.plots.comparison_figure`
  draws comparison.png from it).
- `control`: `algo=controller` (jaxskills.objectives.controller): the skills frozen, a meta-policy
  re-chooses one every `switch_every` steps; eval.json gains the greedy controller's return, a
  uniformly random choice's and the best single skill's.
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

from jaxskills.envs import make_base_env, make_env
from jaxskills.jsonio import write_json
from jaxskills.train.config import Config, planned_steps, resolve_axes, validate
from jaxskills.train.errors import ConfigError, RunError
from jaxskills.train.evaluate import rollout_options
from jaxskills.train.loop import train
from jaxskills.train.rundir import (check_resume, check_run_dir, eval_step, load_config, newest_checkpoint_step,
                                    read_metrics, require_run_dir)
from jaxskills.train.trainer import Trainer, read_newest


def load_skills(run_dir: str, log=None):
    """(config, SACState, env step) of the newest usable checkpoint of the skill run `run_dir`."""
    require_run_dir(run_dir, "--from")
    with open(os.path.join(run_dir, "config.json")) as f:
        raw = json.load(f)  # compared as written (not through today's Config defaults)
    cfg, tr, got = read_newest(run_dir, raw, log=log)
    if got is None:
        raise RunError(f"--from {run_dir}: no usable checkpoint in {run_dir}/checkpoints")
    step, ts, _ = got
    if cfg.num_seeds > 1:  # a --num-seeds skill run: its first seed's skills
        ts = tr.seed_state(ts, 0)
    return cfg, ts.sac, step


def skill_config(src: Config, **changes) -> Config:
    """The source's config with its option switches made explicit (so the new objective feeds the
    skills the input they were trained with), no random-action warm-up, then `changes`."""
    return dataclasses.replace(src, **{**resolve_axes(src), "random_steps": 0, "num_seeds": 1, **changes})


class WarmStart(Trainer):
    """A Trainer whose fresh state (`init`) has the given SAC policy, critics and target critics
    (of a skill run with config `src_cfg`, if given: a misfit then names the env it trained)."""

    def __init__(self, cfg: Config, sac_src, src_cfg: Config | None = None):
        validate(cfg)  # built before `train`, which trusts the trainer it is given
        super().__init__(cfg)
        self.sac_src = sac_src = self.sac.in_layout(sac_src)  # the skill run may be in the other layout
        want = jax.eval_shape(self.sac.init, jax.random.PRNGKey(0))
        shape = lambda t: jax.tree.map(lambda x: (x.shape, x.dtype), t)
        for part in ("policy", "q"):
            if shape(getattr(want, part)) != shape(getattr(sac_src, part)):
                if src_cfg is not None and src_cfg.env != cfg.env:
                    src = make_env(src_cfg.env, src_cfg.backend, 1, 1)
                    raise ConfigError(
                        f"--env {cfg.env}: the skill run trained {src_cfg.env} (observation {src.observation_size}, "
                        f"action {src.action_size}); {cfg.env} has observation {self.obs_size}, action "
                        f"{self.act_size}: its skill networks do not fit; use the skill run's env or one of its sizes")
                skills = (f"--skills continuous --skill-dim {cfg.skill_dim or 2}" if cfg.skills == "continuous"
                          else f"--num-skills {cfg.num_skills}")
                raise ConfigError(
                    f"the skill run's {part} network does not fit this run (policy input "
                    f"{self.objective.policy_input_size}, --hidden {cfg.hidden}, {skills}): keep the skill "
                    f"run's sizes, skills and option switches")

    def init(self, seed=None):
        ts = super().init(seed)
        s = jax.tree.map(jnp.copy, self.sac_src)  # own copies: training donates its state
        return ts.replace(sac=ts.sac.replace(policy=s.policy, q=s.q, q_target=s.q_target))


def warm_trainer(cfg, run_dir, resume):
    """WarmStart from cfg.skills_from, unless resuming a run that has a checkpoint of its own."""
    if resume and newest_checkpoint_step(run_dir) is not None:
        validate(cfg)
        return Trainer(cfg)
    return WarmStart(cfg, load_skills(cfg.skills_from)[1])


def _resumed_config(run_dir, changes, check=True):
    """The run's config with the --resume flags' `changes`, checked by `check_resume` (unless
    check=False) before anything compiles; `warm_trainer` validates it."""
    cfg = dataclasses.replace(load_config(run_dir), **{k: v for k, v in changes.items() if v is not None})
    if check:
        check_resume(run_dir, cfg)
    return cfg


def _finished(run_dir, cfg) -> bool:
    """Whether the run in `run_dir` trained all of cfg's steps and its eval.json evaluates that end."""
    step = newest_checkpoint_step(run_dir) or 0
    return step >= planned_steps(cfg)[1] and eval_step(run_dir) == step


def _new_run(source, run_dir, overwrite, what, **changes):
    """Before anything is loaded or compiled for a new finetune / controller run: the run dir may
    be used, the skill run is a run, and the target env has a reward to maximise. Returns
    (the skill run's config, the new run's config)."""
    check_run_dir(run_dir, False, overwrite)
    require_run_dir(source, "--from")
    src_cfg = load_config(source)
    cfg = (controller_config(src_cfg, source, **changes) if what == "controller" else
           skill_config(src_cfg, algo="sac", skills_from=os.path.abspath(source), **changes))
    require_task_reward(cfg, what)
    validate(cfg)  # (e.g. a --skill-vector that does not fit the skills) before the skill run loads
    return src_cfg, cfg


def require_task_reward(cfg, what):
    """One-line ConfigError where cfg's env has no reward of its own (the mazes, the grids):
    finetuning or a controller there would maximise a reward of 0."""
    from jaxskills.envs.brax_env import BRAX_ENVS

    if cfg.env in BRAX_ENVS:  # every brax env has a reward (and building one takes seconds)
        return
    try:
        env = make_base_env(cfg.env, cfg.backend)
    except ValueError as e:
        raise ConfigError(f"--env: {e}") from None
    if not env.task_reward:
        raise ConfigError(f"--env {cfg.env} has no task reward (its reward is always 0): the {what} would "
                          f"maximise nothing; give --env with a reward of its own (e.g. halfcheetah, mountain_car)")


def _say(train_kw, text):
    if not train_kw.get("quiet"):
        print(text, file=sys.stderr, flush=True)


def _np(x):
    return np.asarray(jax.device_get(x)).tolist()


# --- finetune ----------------------------------------------------------------------------------
def select_skill(cfg: Config, sac_src, src_cfg: Config | None = None):
    """Deterministic return of every skill on cfg's env -> (best skill, per-skill returns): the
    rollouts of `Trainer.evaluate` (same key and episodes, so they equal the run's first evaluation).
    The skills are the objective's evaluated ones with `fixed_skill` 0: the K integer skills, or a
    continuous space's K evaluated vectors (row 0 the `skill_vector` where one is given)."""
    tr = WarmStart(dataclasses.replace(cfg, fixed_skill=0), sac_src, src_cfg)
    K, E = cfg.num_skills, cfg.eval_episodes

    @jax.jit
    def returns(policy):
        r = rollout_options(tr.spec, policy, (), jax.random.PRNGKey(cfg.seed + 1), tr.objective.eval_skills(E))
        return jnp.sum(r["reward"] * r["valid"], 1).reshape(E, K).mean(0)

    ret = np.asarray(returns(sac_src.policy))
    return int(np.argmax(ret)), ret.tolist()


def held_vector(cfg: Config) -> list:
    """The skill vector a continuous finetune run holds (`Extrinsic.held_vector`)."""
    from jaxskills.objectives.registry import make_objective

    return _np(make_objective(cfg, 1).held_vector())


def finetune(source: str | None, run_dir: str, changes: dict, baseline: bool = True, resume: bool = False,
             **train_kw):
    """New run (source, changes: Config fields) or `resume` (changes: total_steps/eval_episodes).
    Returns {"finetune": (trainer, state, rows, eval), "baseline": ... or None, "selection": ...}."""
    sel_path = os.path.join(run_dir, "finetune.json")
    b_dir = os.path.join(run_dir, "baseline")
    if resume:
        cfg = _resumed_config(run_dir, changes, check=False)
        b_cfg = baseline_config(cfg)
        # a finished finetuning part with an unfinished baseline: on to the baseline
        skip = baseline and _finished(run_dir, cfg) and not _finished(b_dir, b_cfg)
        if not skip:
            check_resume(run_dir, cfg)
        sel = json.load(open(sel_path)) if os.path.exists(sel_path) else None
    else:
        src_cfg, cfg = _new_run(source, run_dir, train_kw.get("overwrite", False), "finetuning", **changes)
        _, sac, step = load_skills(source)
        if cfg.skill_every > 0:  # URLB's choice: a uniformly random skill every k steps, none selected
            sel = {"skills_from": cfg.skills_from, "source_step": step, "env": cfg.env,
                   "skill_choice": f"uniformly random, redrawn every {cfg.skill_every} steps and at each "
                                   f"reset (URLB)"}
            _say(train_kw, f"finetuning with a uniformly random skill every {cfg.skill_every} steps "
                           f"(URLB's choice; finetune.json)")
        elif cfg.skill_vector:  # a continuous skill given: held, no choice
            cfg = dataclasses.replace(cfg, fixed_skill=0)
            rets = select_skill(cfg, sac, src_cfg)[1]
            vec = held_vector(cfg)
            sel = {"skills_from": cfg.skills_from, "source_step": step, "env": cfg.env, "skill_vector": vec,
                   "skill_choice": "given (--skill-vector, scaled to unit length)", "initial_return": rets[0]}
            _say(train_kw, f"finetuning the given skill vector ({', '.join(f'{v:.3g}' for v in vec)}): its "
                           f"deterministic return on {cfg.env} {rets[0]:.4g} (finetune.json)")
        else:
            best, rets = select_skill(cfg, sac, src_cfg)
            cfg = dataclasses.replace(cfg, fixed_skill=best)
            sel = {"skills_from": cfg.skills_from, "source_step": step, "env": cfg.env, "best_skill": best,
                   "skill_returns": rets, "initial_return": rets[best]}
            what = f"skill {best} of {len(rets)}"
            if cfg.skills == "continuous":  # row `best` of the evaluated vectors
                sel["skill_vector"] = vec = held_vector(cfg)
                what = (f"skill vector {best} of the {len(rets)} evaluated "
                        f"({', '.join(f'{v:.3g}' for v in vec)})")
            others = [r for k, r in enumerate(rets) if k != best]
            tie = " (tied: the first of them)" if rets.count(rets[best]) > 1 else ""
            _say(train_kw, f"finetuning {what}: the best deterministic return on "
                           f"{cfg.env}, {rets[best]:.4g}{tie}; the other skills {min(others):.4g} to "
                           f"{max(others):.4g} (finetune.json)")
        b_cfg = baseline_config(cfg)
    if resume and skip:
        with open(os.path.join(run_dir, "eval.json")) as f:
            out = (None, None, [], json.load(f))
    else:
        tr = WarmStart(cfg, sac, src_cfg) if not resume else warm_trainer(cfg, run_dir, resume)
        try:
            out = train(cfg, run_dir, resume=resume, trainer=tr, **train_kw)
        finally:  # a new run's selection, once train() has made the run dir
            if not resume and os.path.exists(os.path.join(run_dir, "config.json")):
                write_json(sel_path, sel)
    res = {"finetune": out, "baseline": None, "selection": sel}
    if not baseline or out[3] is None:
        return res
    b_resume = os.path.exists(os.path.join(b_dir, "config.json"))
    res["baseline"] = train(b_cfg, b_dir, resume=b_resume, **train_kw)
    if res["baseline"][3] is not None:
        write_comparison(run_dir, cfg.fixed_skill, sel)
    return res


def baseline_config(cfg: Config) -> Config:
    """SAC from scratch with a finetune run's config and budget: no skill run, one fixed skill
    input (under URLB's random skills, `skill_every`, skill 0 held: plain SAC, as URLB's DDPG)."""
    if cfg.skill_every > 0:
        return dataclasses.replace(cfg, skills_from="", skill_every=0, fixed_skill=0)
    return dataclasses.replace(cfg, skills_from="")


def task_return(cfg: Config, ev: dict) -> float:
    """The downstream return of a finetune / scratch run from its eval.json: the held skill's
    deterministic return, or under random skills (`skill_every`) the mean over all skills (URLB's
    evaluation holds one uniformly random skill for its episodes: this is its expectation)."""
    r = np.asarray(ev["return"], np.float64)
    return float(r.mean()) if cfg.skill_every > 0 else float(r[cfg.fixed_skill])


def write_comparison(run_dir, skill, sel):
    """comparison.json: training return curves and deterministic returns of the finetuned skill and
    of SAC from scratch (same config, seed and budget); `analysis.plots.comparison_figure` draws it."""
    out = {"skill": skill}
    if (sel or {}).get("skill_vector") is not None:
        out["skill_vector"] = sel["skill_vector"]
    for name, d, init in (("finetune", run_dir, (sel or {}).get("initial_return")),
                          ("scratch", os.path.join(run_dir, "baseline"), None)):
        rows = read_metrics(d)
        ev = json.load(open(os.path.join(d, "eval.json")))
        out[name] = {"initial_return": init, "final_return": task_return(load_config(d), ev),
                     "env_steps": [r["env_steps"] for r in rows],
                     "train_ep_return": [r.get("ep_return") for r in rows]}
    write_json(os.path.join(run_dir, "comparison.json"), out)


# --- controller -----------------------------------------------------------------------------------
def controller_config(src: Config, source: str, **changes) -> Config:
    """algo=controller over the skills of `src`. The replay buffer only feeds SAC, which is frozen:
    keep it one batch small (the controller learns from its own segment buffer)."""
    b = changes.get("batch_size") or src.batch_size
    n = max(b, changes.get("num_envs") or src.num_envs)
    base = dict(algo="controller", skills_from=os.path.abspath(source), buffer_size=n, min_replay=b)
    return skill_config(src, **{**base, **changes})


def control(source: str | None, run_dir: str, changes: dict, resume: bool = False, **train_kw):
    """Train the skill controller; returns (trainer, state, rows, eval) with the controller's numbers."""
    if resume:
        cfg = _resumed_config(run_dir, changes)
        tr = warm_trainer(cfg, run_dir, True)
    else:
        src_cfg, cfg = _new_run(source, run_dir, train_kw.get("overwrite", False), "controller", **changes)
        _, sac, _ = load_skills(source)
        tr = WarmStart(cfg, sac, src_cfg)
    tr, ts, rows, ev = train(cfg, run_dir, resume=resume, trainer=tr, **train_kw)
    if ev is None:
        return tr, ts, rows, ev
    ev.update(evaluate_controller(tr, ts, ev["return"]))
    if run_dir:
        write_json(os.path.join(run_dir, "eval.json"), ev)
    _say(train_kw, f"controller return {ev['controller_return']:.4g} on {cfg.env}, against "
                   f"{ev['random_skills_return']:.4g} for a random skill every {cfg.switch_every} steps and "
                   f"{ev['best_skill_return']:.4g} for the best single skill ({ev['best_skill']}, held for the "
                   f"whole episode)")
    return tr, ts, rows, ev


def evaluate_controller(tr, ts, per_skill=None, episodes: int | None = None) -> dict:
    """Greedy controller vs a uniformly random choice of skills (both every k steps; over skill
    vectors, the random ones from the prior), deterministic skills, `eval_episodes` x K episodes
    each; and the best single skill (of the evaluated ones) from `evaluate`."""
    from jaxskills.objectives.controller import rollout

    n = episodes or tr.cfg.eval_episodes * tr.cfg.num_skills
    key = jax.random.PRNGKey(tr.cfg.seed + 2)
    run = jax.jit(rollout, static_argnums=(0, 3, 4))
    g, z, _ = run(tr, ts, key, n, "greedy")
    u = run(tr, ts, key, n, "uniform")[0]
    per_skill = np.asarray(tr.evaluate(ts)["return"] if per_skill is None else per_skill)
    z = np.asarray(z)
    out = {"controller_return": float(np.mean(g)), "random_skills_return": float(np.mean(u)),
           "best_skill": int(np.argmax(per_skill)), "best_skill_return": float(per_skill.max()),
           "switch_every": tr.cfg.switch_every}
    if z.ndim == 3:  # skill vectors [E, T, D]: the mean chosen vector (its length: 1 = always one direction)
        mean = z.reshape(-1, z.shape[-1]).mean(0)
        out.update(mean_skill_vector=_np(mean), mean_skill_vector_length=float(np.linalg.norm(mean)))
    else:
        out["skill_usage"] = _np(np.bincount(z.ravel(), minlength=tr.cfg.num_skills) / z.size)
    return out
