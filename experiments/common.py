"""Command line shared by every experiment: each Config field is a flag, defaults from the preset.

    python -m experiments.diayn_halfcheetah --preset paper --num-envs 1 --run-dir runs/x
    python -m experiments.diayn_halfcheetah --resume runs/x          # continue it
    python -m experiments.common --env point_maze ...                # any env

Exit codes: 0 finished (or stopped by a test hook), 2 bad flags / run dir refused, 3 non-finite
values or no usable checkpoint, 128+signal (130 SIGINT, 143 SIGTERM) stopped by a signal after
writing a checkpoint.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import shlex
import signal
import sys
import time
import typing

from jaxskills.train.config import PRESETS, Config, count, make_config

# flags that may be given with --resume (everything else comes from the run's config.json)
RESUME_FLAGS = ("total_steps", "eval_episodes", "quiet", "checkpoint_every", "checkpoint_minutes",
                "keep_checkpoints", "checkpoint_buffer", "resume")

# algorithms that only make sense over a skill run's networks (--skills-from), and those that
# maximise the env's own reward (refused on an env whose reward is always 0: the mazes, the grids)
SKILL_ALGOS = ("controller",)
TASK_REWARD_ALGOS = ("sac", "controller")


def _field_help():
    """Help per Config field: its metadata's "help" (`jaxskills.train.config._f`)."""
    return {f.name: f.metadata["help"].replace("%", "%%")
            for f in dataclasses.fields(Config) if "help" in f.metadata}


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    def _get_help_string(self, action):
        h = action.help or ""
        return h if "default:" in h else super()._get_help_string(action)


def _tuple(s: str):
    try:
        return tuple(int(x) for x in s.replace("x", ",").split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected layer widths like 256,256, got '{s}'")


def _floats(s: str):
    try:
        return tuple(float(x) for x in s.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers like 0.6,0.8 or 0.5,-1.2, got '{s}'")


def _tuple_type(hint):
    """The parser of a tuple field's flag: numbers (Tuple[float, ...]) or layer widths."""
    return _floats if hint == typing.Tuple[float, ...] else _tuple


def _flag(name):
    return "--" + name.replace("_", "-")


def _algo_help(text):
    from jaxskills.objectives.registry import algo_names

    return f"{text}: {' | '.join(algo_names())}"


def build_parser(defaults: Config, description: str, fixed=()) -> argparse.ArgumentParser:
    from jaxskills.cli import Parser
    from jaxskills.train.migrate import retired_flag

    p = Parser(description=description, formatter_class=_Formatter, allow_abbrev=False,
               refuse=retired_flag,  # a retired flag names the one to use
               epilog="exit codes: 0 done, 2 bad flags or run dir refused, 3 non-finite "
                      "values or no usable checkpoint, 130/143 stopped by SIGINT/SIGTERM "
                      "(checkpoint written; continue with --resume). See docs/RUNS.md.")
    p.add_argument("--run-dir", default=None, help="where results go (default: runs/<algo>_<env>_<preset>_s<seed>_<time>)")
    p.add_argument("--resume", metavar="RUN_DIR", default=None,
                   help="continue the run in RUN_DIR from its newest good checkpoint, with its config.json "
                        f"(only {', '.join(_flag(f) for f in RESUME_FLAGS[:-1])} may be given too)")
    p.add_argument("--overwrite", action="store_true", help="delete an existing --run-dir and start again")
    p.add_argument("--quiet", action="store_true", help="no progress line (logs, CI)")
    p.add_argument("--checkpoint-every", type=count, default=None,
                   help="env steps between checkpoints, rounded up to whole logging intervals; 0: only at "
                        "the end (default: None = every --log-every interval while the training state is "
                        "<= 256 MB, else every 5 minutes)")
    p.add_argument("--checkpoint-minutes", type=float, default=0.0,
                   help="also checkpoint after the first interval ending this many minutes after the "
                        "previous checkpoint (default: %(default)s = only as --checkpoint-every says)")
    p.add_argument("--keep-checkpoints", type=count, default=3, help="how many recent checkpoints to keep")
    p.add_argument("--checkpoint-buffer", action=argparse.BooleanOptionalAction, default=True,
                   help="include the replay buffer in checkpoints (without it, resume is not exact)")
    hints = typing.get_type_hints(Config)
    helps = _field_help()
    for f in dataclasses.fields(Config):
        if f.name in fixed:
            continue
        d = getattr(defaults, f.name)
        t = hints[f.name]
        kw = {"default": d, "dest": f.name, "help": helps.get(f.name, f.name.replace("_", " "))}
        if f.name == "preset":
            kw.update(choices=list(PRESETS))
        elif f.name == "algo":
            kw.update(help=_algo_help(kw["help"]))
        elif f.name == "backend" and "env" in fixed and not _is_brax(defaults.env):
            kw.update(help=argparse.SUPPRESS)  # brax's pipeline: nothing to choose for this env
        elif t is bool or t == typing.Optional[bool]:
            kw.update(action=argparse.BooleanOptionalAction)
        elif t == typing.Tuple[float, ...]:
            kw.update(type=_floats, metavar="X,Y")
            kw["default"] = ",".join(map(str, d))  # shown as 0.6,0.8; parsed by type
        elif "Tuple" in str(t) or "tuple" in str(t):
            kw.update(type=_tuple, metavar="W,W")
            kw["default"] = ",".join(map(str, d))  # shown as 256,256; parsed by type
        else:
            kw.update(type=count if t is int else t if t in (float, str) else str)
        p.add_argument(_flag(f.name), **kw)
    return p


def _given(parser, argv):
    """dests of the flags present on the command line."""
    out = set()
    for a in argv:
        if a.startswith("--"):
            act = parser._option_string_actions.get(a.split("=")[0])
            if act is not None:
                out.add(act.dest)
    return out


def _is_brax(env):
    from jaxskills.envs.brax_env import BRAX_ENVS

    return env in BRAX_ENVS


def _module():
    """The module run as `python -m ...` (experiments.common when called from Python)."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    return spec.name if spec and spec.name else "experiments.common"


def _resume_command(run_dir):
    return f"python -m {_module()} --resume {shlex.quote(run_dir)}"


def main(argv=None, *, env: str | None = None, algo: str | None = None, description: str = "", **fixed_overrides):
    """Parse flags (preset and env first, so that --help shows the real defaults) and train.

    env / algo: what a per-env / per-algorithm module trains (None: any, from --env / --algo;
    the default algorithm is diayn); --resume of a run of another env or algorithm is refused."""
    from jaxskills import cli_setup; cli_setup()  # XLA GPU defaults, quiet third-party start-up: before JAX starts
    argv = sys.argv[1:] if argv is None else argv
    given_env = [argv[i + 1] if a == "--env" and i + 1 < len(argv) else a[6:] for i, a in enumerate(argv)
                 if a == "--env" or a.startswith("--env=")]
    if env is not None and given_env:
        print(f"error: --env: python -m {_module()} trains {env}; for another env use "
              f"python -m experiments.run --algo {algo or 'diayn'} --env {given_env[0]}", file=sys.stderr)
        return 2
    given_algo = [argv[i + 1] if a == "--algo" and i + 1 < len(argv) else a[7:] for i, a in enumerate(argv)
                  if a == "--algo" or a.startswith("--algo=")]
    if algo is not None and given_algo:  # a per-algorithm module, as a per-env module refuses --env
        print(f"error: --algo: python -m {_module()} trains {algo}; for another algorithm use "
              f"python -m experiments.run --algo {given_algo[0]} --env {env or 'ENV'}", file=sys.stderr)
        return 2
    pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    pre.add_argument("--preset", default="demo")
    pre.add_argument("--env", default=env or "halfcheetah")
    pre.add_argument("--algo", default=algo or "diayn")
    known, _ = pre.parse_known_args(argv)
    fixed = tuple(k for k, v in (("env", env), ("algo", algo)) if v is not None)
    try:
        defaults = make_config(known.preset, known.env, algo=known.algo, **fixed_overrides)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    parser = build_parser(defaults, description or f"Train {algo or 'diayn'} on {env or 'an env'}", fixed)
    args = parser.parse_args(argv)
    from jaxskills.train.errors import ConfigError
    from jaxskills.train.loop import train
    from jaxskills.train.rundir import check_resume, load_config, require_run_dir

    vals = {f.name: getattr(args, f.name) for f in dataclasses.fields(Config) if f.name not in fixed}
    hints = typing.get_type_hints(Config)
    vals = {k: (_tuple_type(hints[k])(v) if isinstance(v, str) and isinstance(getattr(defaults, k), tuple) else v)
            for k, v in vals.items()}
    if env is not None:
        vals["env"] = env
    if algo is not None:
        vals["algo"] = algo
    state = {"run_dir": args.resume or args.run_dir}

    def body():
        run_dir = state["run_dir"]
        if args.resume:
            errs = [f"{_flag(k)}: cannot be changed on --resume (the run's config is "
                    f"{os.path.join(args.resume, 'config.json')}); start a new run instead"
                    for k in sorted(_given(parser, argv) - set(RESUME_FLAGS)) if k not in ("run_dir", "overwrite")]
            if args.overwrite:
                errs.append("--resume and --overwrite exclude each other")
            if args.run_dir and os.path.abspath(args.run_dir) != os.path.abspath(args.resume):
                errs.append("--run-dir: give either --run-dir or --resume RUN_DIR, not both")
            if errs:
                raise ConfigError("\n".join(errs))
            require_run_dir(args.resume, "--resume")
            cfg = load_config(args.resume)
            if (env is not None and cfg.env != env) or (algo is not None and cfg.algo != algo):
                raise ConfigError(f"--resume {args.resume}: that run trains {cfg.algo} on {cfg.env}; "
                                  f"python -m {_module()} trains {algo or 'any algorithm'} on {env or 'any env'}: "
                                  f"use python -m experiments.run --resume {args.resume}")
            for name in ("total_steps", "eval_episodes"):
                if name in _given(parser, argv):
                    cfg = dataclasses.replace(cfg, **{name: vals[name]})
            check_resume(args.resume, cfg)
        else:
            cfg = Config(**vals)
            if cfg.algo in SKILL_ALGOS and not cfg.skills_from:
                raise ConfigError(f"--algo {cfg.algo} needs --skills-from RUN_DIR (the skill run whose skills it "
                                  f"switches between; or python -m experiments.controller --from RUN_DIR)")
            if cfg.algo in TASK_REWARD_ALGOS:  # as experiments.finetune / controller refuse it
                from jaxskills.train.transfer import require_task_reward

                if cfg.skills_from:
                    require_run_dir(cfg.skills_from, "--skills-from")
                require_task_reward(cfg, "SAC run" if cfg.algo == "sac" else cfg.algo)
        if run_dir is None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            run_dir = os.path.join("runs", f"{cfg.algo}_{cfg.env}_{cfg.preset}_s{cfg.seed}_{stamp}")
        state["run_dir"] = run_dir
        with contextlib.redirect_stdout(sys.stderr):  # what libraries print (mujoco's "Failed to import warp")
            run(cfg, run_dir)

    def run(cfg, run_dir):
        trainer = None
        if cfg.skills_from:  # start from that skill run's SAC networks (as experiments.finetune does)
            from jaxskills.train.transfer import warm_trainer

            require_run_dir(cfg.skills_from, "--skills-from")
            trainer = warm_trainer(cfg, run_dir, bool(args.resume))
        train(cfg, run_dir, resume=bool(args.resume), overwrite=args.overwrite, quiet=args.quiet,
              checkpoints=checkpoint_policy(args), trainer=trainer)

    return guarded(body, state, _resume_command)


def checkpoint_policy(args):
    """The --checkpoint-* and --keep-checkpoints flags as `train`'s CheckpointPolicy."""
    from jaxskills.train.loop import CheckpointPolicy

    return CheckpointPolicy(every=args.checkpoint_every, minutes=args.checkpoint_minutes,
                            keep=args.keep_checkpoints, buffer=args.checkpoint_buffer)


def guarded(body, state, resume_command):
    """Run `body()`; turn a run's failures into one-line messages and exit codes (docs/RUNS.md):
    2 bad flags / refused run dir, 3 non-finite or no usable checkpoint, 128 + signal when stopped."""
    from jaxskills.train.errors import ConfigError, Interrupted, RunError

    try:
        body()
        print(state["run_dir"], flush=True)  # alone on stdout: RUN=$(python -m experiments.diayn_maze --quiet)
    except ConfigError as e:
        for line in str(e).splitlines():
            print(f"error: {line}", file=sys.stderr)
        return 2
    except RunError as e:  # non-finite values, no usable checkpoint
        print(f"error: {e}", file=sys.stderr)
        return 3
    except OSError as e:  # a path that cannot be written (read-only, full disk) or read
        if not e.filename:
            raise
        print(f"error: {e.filename}: {e.strerror or e}", file=sys.stderr)
        return 2
    except Interrupted as e:
        print(f"{e.where}; resume with: {resume_command(e.run_dir)}", file=sys.stderr)
        return 128 + e.signum
    except KeyboardInterrupt as e:  # SIGINT (or SIGTERM, `StartupInterrupted`) during start-up
        rd = state.get("run_dir")
        hint = f"resume with: {resume_command(rd)}" if rd and os.path.exists(os.path.join(rd, "config.json")) \
            else "start again"
        signum = getattr(e, "signum", signal.SIGINT)
        print(f"stopped by {signal.Signals(signum).name} before training started (no checkpoint yet); {hint}",
              file=sys.stderr)
        return 128 + signum
    return 0


if __name__ == "__main__":  # any env: python -m experiments.common --env point_maze ...
    sys.exit(main())
