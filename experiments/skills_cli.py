"""Command line of `experiments.finetune` and `experiments.controller` (putting learned skills
to work). Every Config field is a flag, its default taken from the skill run given by --from (not
from a preset); --resume RUN_DIR continues such a run like any other (experiments.common)."""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import sys
import time

from experiments.common import RESUME_FLAGS, _given, build_parser, checkpoint_policy, guarded
from jaxskills.train.config import Config

FIXED = ("algo", "skills_from", "fixed_skill", "preset")  # set by the command, not flags


def _defaults(kind, source):
    from jaxskills.train import transfer
    from jaxskills.train.rundir import load_config

    src = load_config(source)
    if kind == "finetune":
        return transfer.skill_config(src, algo="sac", skills_from=os.path.abspath(source))
    return transfer.controller_config(src, source)


def main(argv=None, *, kind: str, description: str):
    """`description`: the command's docstring; --help shows its first paragraph."""
    from jaxskills import cli_setup; cli_setup()  # XLA GPU defaults, quiet third-party start-up: before JAX starts
    from jaxskills.train import transfer
    from jaxskills.train.errors import ConfigError
    from jaxskills.train.rundir import load_config, require_run_dir

    argv = sys.argv[1:] if argv is None else argv
    pre = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    pre.add_argument("--from", dest="source")
    pre.add_argument("--resume")
    known, _ = pre.parse_known_args(argv)
    state = {}

    def body():
        for flag, d in (("--resume", known.resume), ("--from", known.source)):
            if d:
                require_run_dir(d, flag)
        defaults = load_config(known.resume) if known.resume else \
            _defaults(kind, known.source) if known.source else Config(algo="sac" if kind == "finetune" else kind)
        parser = build_parser(defaults, " ".join(description.split("\n\n")[0].split()), FIXED)
        if not (known.resume or known.source):  # the defaults are the skill run's, not Config's
            fields = {f.name for f in dataclasses.fields(Config)}
            for act in parser._actions:
                if act.dest in fields and act.help != argparse.SUPPRESS:
                    act.help = f"{act.help} (default: the --from run's value)"
        parser.add_argument("--from", dest="source", metavar="RUN_DIR", default=None,
                            help="the skill run (its newest checkpoint) whose skills are used")
        if kind == "finetune":
            parser.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=True,
                                help="also train SAC from scratch (same config, seed, budget) in RUN_DIR/baseline "
                                     "and write comparison.json / comparison.png")
        args = parser.parse_args(argv)
        given = _given(parser, argv)
        fields = {f.name for f in dataclasses.fields(Config)} - set(FIXED)
        changes = {k: getattr(args, k) for k in given & fields}
        if args.resume:
            if args.source:
                raise ConfigError("--from: give either --from RUN_DIR (a new run) or --resume RUN_DIR (continue one)")
            bad = sorted(given - set(RESUME_FLAGS) - {"run_dir", "baseline"})
            if bad:
                raise ConfigError("\n".join(f"--{k.replace('_', '-')}: cannot be changed on --resume (the run's "
                                            f"config is {os.path.join(args.resume, 'config.json')})" for k in bad))
            if args.run_dir and os.path.abspath(args.run_dir) != os.path.abspath(args.resume):
                raise ConfigError("--run-dir: give either --run-dir or --resume RUN_DIR, not both")
            want = "sac" if kind == "finetune" else "controller"
            if defaults.algo != want or not defaults.skills_from:
                raise ConfigError(f"--resume {args.resume}: that run trains {defaults.algo} on {defaults.env}, "
                                  f"not a {kind} run; use python -m experiments.run --resume {args.resume}")
            run_dir = state["run_dir"] = args.resume
        elif not args.source:
            raise ConfigError("--from RUN_DIR (a skill run) is required, or --resume RUN_DIR")
        else:
            cfg = dataclasses.replace(defaults, **changes)
            stamp = time.strftime("%Y%m%d-%H%M%S")
            run_dir = state["run_dir"] = args.run_dir or os.path.join("runs", f"{kind}_{cfg.env}_s{cfg.seed}_{stamp}")
        kw = dict(resume=bool(args.resume), quiet=args.quiet, checkpoints=checkpoint_policy(args))
        if not args.resume:
            kw["overwrite"] = args.overwrite
        with contextlib.redirect_stdout(sys.stderr):  # what libraries print (mujoco's "Failed to import warp")
            if kind == "finetune":
                res = transfer.finetune(args.source, run_dir, changes, baseline=args.baseline, **kw)
                if res["baseline"] and res["baseline"][3] is not None:  # comparison.json written
                    from jaxskills.analysis.plots import comparison_figure

                    comparison_figure(run_dir)
            else:
                transfer.control(args.source, run_dir, changes, **kw)

    return guarded(body, state, lambda d: f"python -m experiments.{kind} --resume {d}")
