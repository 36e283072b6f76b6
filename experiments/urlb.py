"""The URLB protocol on MuJoCo Playground's DM Control tasks, in one command.

    python -m experiments.urlb --algo diayn --domain walker \
        [--pretrain-steps 2000000 --finetune-steps 100000 --seeds N --out DIR] [Config flags]

URLB (Laskin et al. 2021, arXiv 2110.15191; code rll-research/url_benchmark): per seed,
1. reward-free pre-training of --algo on the domain's primal task (`dmc_benchmark.py:PRIMAL_TASKS`:
   walker -> walker_stand; the intrinsic reward alone is used, so the task does not matter beyond
   its dynamics, which the domain's tasks share);
2. for each downstream task of the domain, fine-tuning on the task's reward from the pre-trained
   policy and critics (`jaxskills.train.transfer.finetune`). The skill follows URLB's fine-tuning
   of skill agents by default (--skill-choice urlb): a uniformly random skill at each reset and
   every --skill-every 50 steps (`finetune.py` calls `agent.init_meta()` per episode and
   `agent.update_meta()` per step; `agent/diayn.py` redraws every `update_skill_every_step` = 50),
   and the downstream return is the mean over skills of their deterministic returns (URLB's
   `eval()` holds one random skill for its episodes: this is its expectation). `--skill-choice
   best` instead fixes the skill with the best return on the task (DIAYN §4.2; experiments.finetune);
3. SAC from scratch with the same config, seed and fine-tuning budget (URLB's from-scratch DDPG).

Differences from URLB, stated: SAC (jaxskills' learner) instead of DDPG with n-step returns; the
whole critic is copied from pre-training (URLB copies the critic's trunk, `init_critic`); no
random-action phase in fine-tuning or from scratch (URLB: 4000 frames, `num_seed_frames`); the
domains are MuJoCo Playground's MJX ports of dm_control, which has walker (stand, walk, run, not
URLB's flip, a custom task of URLB's own), cheetah (run) and hopper (stand, hop), but neither
quadruped nor jaco (URLB's other domains). Cheetah and hopper are not URLB domains: their rows
have no published numbers.

OUT gets `pretrain_s<seed>/`, `<task>_finetune_s<seed>/`, `<task>_scratch_s<seed>/` (ordinary run
dirs), `urlb.json` (the settings; a rerun with others is refused), `results.json` (strict JSON),
`table.md` and `curves.png` (of the tasks and seeds asked for this time). Rerunning the command
continues: finished parts (an eval.json) are skipped, interrupted ones resumed from their newest
checkpoint; a rerun may ask for other --tasks / --seeds in the same OUT, not other settings.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys

from experiments.common import _tuple, guarded
from jaxskills.cli import Parser
from jaxskills.train.config import count

# downstream tasks per domain (Playground's names), the primal task pre-training runs on
DOMAINS = {
    "walker": {"tasks": ("stand", "walk", "run"), "primal": "stand"},
    "cheetah": {"tasks": ("run",), "primal": "run"},
    "hopper": {"tasks": ("stand", "hop"), "primal": "stand"},
}
URLB_SKILL_EVERY = 50  # agent/diayn.yaml: update_skill_every_step
URLB_SKILLS = 16  # agent/diayn.yaml: skill_dim

# URLB's published numbers (states, 2M pre-training frames, 100k fine-tuning frames) for DIAYN and
# from-scratch DDPG, per "<domain>_<task>": {"diayn": (mean, source), "scratch": (mean, source)}.
# Empty: no number of the URLB paper's table (arXiv 2110.15191) is in the repo, and numbers quoted
# from memory are not citations. Fill in with the source named beside each number; the table
# prints an empty column until then.
PUBLISHED: dict = {}

# Config fields that pass through (they shape pre-training, and fine-tuning inherits them)
PASS = ("preset", "num_envs", "num_skills", "episode_length", "batch_size", "utd", "buffer_size",
        "min_replay", "hidden", "disc_hidden", "lr", "disc_lr", "alpha", "auto_alpha", "gamma", "tau",
        "log_every", "eval_episodes", "backend", "random_steps")


def build_parser():
    from jaxskills.train.migrate import retired_flag

    p = Parser(description=__doc__.splitlines()[0], allow_abbrev=False, refuse=retired_flag,
               formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--algo", default="diayn", help="skill-discovery algorithm pre-trained (diayn, vic, valor, proposal)")
    p.add_argument("--domain", default="walker", choices=list(DOMAINS))
    p.add_argument("--tasks", default=None, help="comma-separated subset of the domain's tasks (default: all)")
    p.add_argument("--pretrain-steps", type=count, default=2_000_000, help="reward-free pre-training env steps (URLB: 2M frames)")
    p.add_argument("--finetune-steps", type=count, default=100_000, help="fine-tuning env steps per task, also SAC from scratch's (URLB: 100k)")
    p.add_argument("--seeds", type=count, default=1, help="seeds --seed .. --seed + N - 1")
    p.add_argument("--seed", type=count, default=0)
    p.add_argument("--skill-choice", default="urlb", choices=("urlb", "best"),
                   help="urlb: a uniformly random skill every --skill-every steps; best: the skill with the best task return, held")
    p.add_argument("--skill-every", type=count, default=URLB_SKILL_EVERY)
    p.add_argument("--out", default=None, help="results dir (default: runs/urlb_<algo>_<domain>)")
    p.add_argument("--quiet", action="store_true")
    for name in PASS:
        flag = "--" + name.replace("_", "-")
        if name == "auto_alpha":
            p.add_argument(flag, dest=name, action=argparse.BooleanOptionalAction, default=None)
        elif name in ("hidden", "disc_hidden"):
            p.add_argument(flag, dest=name, type=_tuple, default=None, metavar="W,W")
        else:
            t = {"preset": str, "backend": str}.get(name, float if name in ("utd", "lr", "disc_lr", "alpha", "gamma", "tau") else int)
            p.add_argument(flag, dest=name, type=t, default=None, help="Config field (default: the preset's)")
    return p


def settings(args) -> dict:
    """What identifies the results in OUT (a rerun with other values is refused)."""
    d = DOMAINS[args.domain]
    tasks = d["tasks"] if not args.tasks else tuple(t.strip() for t in args.tasks.split(",") if t.strip())
    overrides = {k: getattr(args, k) for k in PASS if getattr(args, k) is not None}
    overrides.setdefault("num_skills", URLB_SKILLS)
    if "hidden" in overrides:
        overrides["hidden"] = list(overrides["hidden"])
    if "disc_hidden" in overrides:
        overrides["disc_hidden"] = list(overrides["disc_hidden"])
    return {"algo": args.algo, "domain": args.domain, "tasks": list(tasks), "pretrain_steps": args.pretrain_steps,
            "finetune_steps": args.finetune_steps, "seeds": [args.seed + i for i in range(args.seeds)],
            "skill_choice": args.skill_choice, "skill_every": args.skill_every if args.skill_choice == "urlb" else 0,
            "overrides": overrides}


def check(st) -> list:
    errs = []
    bad = [t for t in st["tasks"] if t not in DOMAINS[st["domain"]]["tasks"]]
    if bad or not st["tasks"]:
        errs.append(f"--tasks: {', '.join(bad) or '(none)'} not among {st['domain']}'s tasks: "
                    f"{', '.join(DOMAINS[st['domain']]['tasks'])}")
    for name in ("pretrain_steps", "finetune_steps"):
        if st[name] < 1:
            errs.append(f"--{name.replace('_', '-')} must be >= 1, got {st[name]}")
    if not st["seeds"]:
        errs.append("--seeds must be >= 1")
    if st["skill_choice"] == "urlb" and st["skill_every"] < 1:
        errs.append(f"--skill-every must be >= 1 with --skill-choice urlb, got {st['skill_every']}")
    return errs


def env_of(domain, task):
    return f"dmc_{domain}_{task}"


def pretrain_config(st, seed):
    from jaxskills.train.config import make_config

    o = dict(st["overrides"])
    preset = o.pop("preset", "demo")
    o = {k: (tuple(v) if isinstance(v, list) else v) for k, v in o.items()}
    env = env_of(st["domain"], DOMAINS[st["domain"]]["primal"])
    return make_config(preset, env, algo=st["algo"], total_steps=st["pretrain_steps"], seed=seed, **o)


def _done(d):
    return os.path.exists(os.path.join(d, "eval.json"))


def _started(d):
    return os.path.exists(os.path.join(d, "config.json"))


def _log(msg, quiet):
    if not quiet:
        print(f"[urlb] {msg}", file=sys.stderr, flush=True)


def run_all(st, out, quiet=False, train_kw=None):
    """Every part of the protocol that has not finished yet; then the table and the plot."""
    from jaxskills.train import transfer
    from jaxskills.train.errors import ConfigError
    from jaxskills.train.loop import train
    from jaxskills.train.rundir import load_config

    train_kw = dict(quiet=quiet, **(train_kw or {}))
    os.makedirs(out, exist_ok=True)
    sp = os.path.join(out, "urlb.json")
    # other tasks or seeds may join an OUT (each part is its own run dir); other settings may not
    union = dict(st)
    if os.path.exists(sp):
        old = json.load(open(sp))
        diff = sorted(k for k in set(old) | set(st) if k not in ("tasks", "seeds") and old.get(k) != st.get(k))
        if diff:
            raise ConfigError(f"--out {out} holds results made with other settings ({', '.join(diff)}: "
                              f"{', '.join(f'{k}={old.get(k)!r}' for k in diff)}); use another --out")
        union["tasks"] = old["tasks"] + [t for t in st["tasks"] if t not in old["tasks"]]
        union["seeds"] = sorted(set(old["seeds"]) | set(st["seeds"]))
    with open(sp, "w") as f:
        json.dump(union, f, indent=1)
    for seed in st["seeds"]:
        pre = os.path.join(out, f"pretrain_s{seed}")
        if not _done(pre):
            _log(f"pre-training {st['algo']} (seed {seed}, {st['pretrain_steps']:,} steps) in {pre}", quiet)
            cfg = load_config(pre) if _started(pre) else pretrain_config(st, seed)
            train(cfg, pre, resume=_started(pre), **train_kw)
        for task in st["tasks"]:
            env = env_of(st["domain"], task)
            ft = os.path.join(out, f"{task}_finetune_s{seed}")
            if not _done(ft):
                _log(f"fine-tuning on {env} (seed {seed}) in {ft}", quiet)
                changes = {"env": env, "total_steps": st["finetune_steps"], "skill_every": st["skill_every"],
                           "seed": seed}
                transfer.finetune(None if _started(ft) else pre, ft, {} if _started(ft) else changes,
                                  baseline=False, resume=_started(ft), **train_kw)
            sc = os.path.join(out, f"{task}_scratch_s{seed}")
            if not _done(sc):
                _log(f"SAC from scratch on {env} (seed {seed}) in {sc}", quiet)
                cfg = load_config(sc) if _started(sc) else transfer.baseline_config(load_config(ft))
                train(cfg, sc, resume=_started(sc), **train_kw)
    res = collect(st, out)
    write_outputs(res, out)
    return res


def _curve(run_dir):
    from jaxskills.train.rundir import read_metrics

    rows = read_metrics(run_dir)
    return [r["env_steps"] for r in rows], [_num(r.get("ep_return")) for r in rows]


def _num(v):
    return None if v is None or not math.isfinite(float(v)) else float(v)


def _stats(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return {"mean": None, "min": None, "max": None, "n": 0}
    return {"mean": sum(xs) / len(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def collect(st, out):
    """results.json's content: per task, per-seed downstream returns and their mean and range."""
    from jaxskills.train.rundir import load_config
    from jaxskills.train.transfer import task_return

    rows = []
    for task in st["tasks"]:
        per = {"finetune": [], "scratch": []}
        curves = {"finetune": [], "scratch": []}
        for seed in st["seeds"]:
            for kind in per:
                d = os.path.join(out, f"{task}_{kind}_s{seed}")
                ev = json.load(open(os.path.join(d, "eval.json")))
                per[kind].append(task_return(load_config(d), ev))
                curves[kind].append(dict(zip(("env_steps", "ep_return"), _curve(d))))
        key = f"{st['domain']}_{task}"
        pub = PUBLISHED.get(key, {})
        rows.append({"task": key, "env": env_of(st["domain"], task),
                     "finetune": {**_stats(per["finetune"]), "per_seed": per["finetune"]},
                     "scratch": {**_stats(per["scratch"]), "per_seed": per["scratch"]},
                     "urlb_diayn": (pub.get("diayn") or (None, None))[0],
                     "urlb_diayn_source": (pub.get("diayn") or (None, None))[1],
                     "urlb_scratch": (pub.get("scratch") or (None, None))[0],
                     "urlb_scratch_source": (pub.get("scratch") or (None, None))[1],
                     "curves": curves})
    return {"settings": st, "rows": rows,
            "note": ("downstream return: mean over skills of their deterministic episode returns "
                     "(URLB's random skill)" if st["skill_every"] else "the held best skill's deterministic return")
            + f"; {st['pretrain_steps']:,} pre-training and {st['finetune_steps']:,} fine-tuning env steps per seed; "
              "URLB columns: published numbers where a source is given, else empty (not found; see experiments/urlb.py)"}


def _fmt(s):
    if s["mean"] is None:
        return ""
    if s["n"] == 1:
        return f"{s['mean']:.1f}"
    return f"{s['mean']:.1f} [{s['min']:.1f}, {s['max']:.1f}]"


def write_outputs(res, out):
    with open(os.path.join(out, "results.json"), "w") as f:
        json.dump(res, f, indent=1, allow_nan=False)  # strict JSON: missing values are null
    st = res["settings"]
    lines = [f"# URLB protocol: {st['algo']} on {st['domain']}", "",
             f"{st['pretrain_steps']:,} reward-free pre-training steps, {st['finetune_steps']:,} fine-tuning steps, "
             f"seeds {', '.join(map(str, st['seeds']))}; mean [min, max] over seeds. {res['note']}.", "",
             f"| task | {st['algo']} fine-tuned (ours) | SAC from scratch (ours) | URLB DIAYN (published) | URLB DDPG from scratch (published) |",
             "| --- | --- | --- | --- | --- |"]
    for r in res["rows"]:
        pub = lambda v, s: "" if v is None else f"{v:g} ({s})"  # noqa: E731
        lines.append(f"| {r['task']} | {_fmt(r['finetune'])} | {_fmt(r['scratch'])} | "
                     f"{pub(r['urlb_diayn'], r['urlb_diayn_source'])} | {pub(r['urlb_scratch'], r['urlb_scratch_source'])} |")
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    plot_curves(res, os.path.join(out, "curves.png"))


def plot_curves(res, path):
    from jaxskills.analysis.plots import plt

    rows = res["rows"]
    fig, axes = plt.subplots(1, len(rows), figsize=(4.2 * len(rows), 3.2), squeeze=False)
    for ax, r in zip(axes[0], rows):
        for kind, c in (("finetune", "tab:blue"), ("scratch", "tab:orange")):
            for i, cv in enumerate(r["curves"][kind]):
                ys = [float("nan") if v is None else v for v in cv["ep_return"]]
                ax.plot(cv["env_steps"], ys, color=c, alpha=0.8, lw=1.2,
                        label=("fine-tuned" if kind == "finetune" else "SAC from scratch") if i == 0 else None)
        ax.set_title(r["task"], fontsize=9)
        ax.set_xlabel("fine-tuning env steps")
        ax.set_ylabel("training episode return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    st = settings(args)
    out = args.out or os.path.join("runs", f"urlb_{args.algo}_{args.domain}")
    state = {"run_dir": out}

    def body():
        from jaxskills.train.config import validate
        from jaxskills.train.errors import ConfigError

        errs = check(st)
        if not errs:  # the pre-training config, and the env (the Playground extra), before anything compiles
            try:
                validate(pretrain_config(st, st["seeds"][0]))
            except ValueError as e:
                errs += str(e).splitlines()
        if errs:
            raise ConfigError("\n".join(errs))
        res = run_all(st, out, quiet=args.quiet)
        if not args.quiet:
            print(open(os.path.join(out, "table.md")).read())
        return res

    return guarded(body, state, lambda d: f"python -m experiments.urlb {' '.join(sys.argv[1:])}")


if __name__ == "__main__":
    sys.exit(main())
