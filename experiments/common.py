"""Command line shared by every experiment: each Config field is a flag, defaults from the preset.

    python -m experiments.diayn_halfcheetah --preset paper --num-envs 1 --run-dir runs/x
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import typing

from jaxskills.train.config import PRESETS, Config, make_config


def _tuple(s: str):
    try:
        return tuple(int(x) for x in s.replace("x", ",").split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected layer widths like 256,256, got '{s}'")


def _flag(name):
    return "--" + name.replace("_", "-")


def build_parser(defaults: Config, description: str, fixed=()) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--run-dir", default=None, help="where results go (default: runs/<algo>_<env>_<time>)")
    p.add_argument("--resume", metavar="RUN_DIR", default=None, help="continue the run in RUN_DIR from its newest good checkpoint")
    p.add_argument("--overwrite", action="store_true", help="delete an existing --run-dir and start again")
    p.add_argument("--quiet", action="store_true", help="no progress line (logs, CI)")
    p.add_argument("--checkpoint-every", type=int, default=None, help="env steps between checkpoints (default: every logging interval)")
    p.add_argument("--keep-checkpoints", type=int, default=3, help="how many recent checkpoints to keep")
    p.add_argument("--checkpoint-buffer", action=argparse.BooleanOptionalAction, default=True,
                   help="include the replay buffer in checkpoints (without it, resume is not exact)")
    hints = typing.get_type_hints(Config)
    for f in dataclasses.fields(Config):
        if f.name in fixed:
            continue
        d = getattr(defaults, f.name)
        t = hints[f.name]
        kw = {"default": d, "dest": f.name}
        if f.name == "preset":
            kw.update(choices=list(PRESETS), help="hyper-parameter preset (sets the other defaults)")
        elif t is bool:
            kw.update(action=argparse.BooleanOptionalAction)
        elif "Tuple" in str(t) or "tuple" in str(t):
            kw.update(type=_tuple, help="layer widths, e.g. 256,256")
        else:
            kw.update(type=t if t in (int, float, str) else str)
        p.add_argument(_flag(f.name), **kw)
    return p


def main(argv=None, *, env: str | None = None, algo: str = "diayn", description: str = "", **fixed_overrides):
    """Parse flags (preset and env first, so that --help shows the real defaults) and train."""
    argv = sys.argv[1:] if argv is None else argv
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", default="demo")
    pre.add_argument("--env", default=env or "halfcheetah")
    pre.add_argument("--algo", default=algo)
    known, _ = pre.parse_known_args(argv)
    fixed = tuple(k for k in ("env",) if env is not None)
    try:
        defaults = make_config(known.preset, known.env, algo=known.algo, **fixed_overrides)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    parser = build_parser(defaults, description or f"Train {algo} on {env or 'an env'}", fixed)
    args = parser.parse_args(argv)
    from jaxskills.train.loop import load_config, train

    vals = {f.name: getattr(args, f.name) for f in dataclasses.fields(Config) if f.name not in fixed}
    if env is not None:
        vals["env"] = env
    run_dir = args.resume or args.run_dir
    try:
        if args.resume:
            cfg = load_config(args.resume)
            given = {a.split("=")[0] for a in argv if a.startswith("--")}
            for name in ("total_steps", "log_every", "eval_episodes"):
                if _flag(name) in given:
                    cfg = dataclasses.replace(cfg, **{name: vals[name]})
        else:
            cfg = Config(**vals)
        if run_dir is None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            run_dir = os.path.join("runs", f"{cfg.algo}_{cfg.env}_{cfg.preset}_s{cfg.seed}_{stamp}")
        ce = args.checkpoint_every if args.checkpoint_every is not None else cfg.log_every
        train(cfg, run_dir, resume=bool(args.resume), overwrite=args.overwrite, quiet=args.quiet,
              checkpoint_every=ce, keep_checkpoints=args.keep_checkpoints,
              checkpoint_buffer=args.checkpoint_buffer)
    except (ValueError, FileExistsError, FileNotFoundError) as e:
        for line in str(e).splitlines():
            print(f"error: {line}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # NonFiniteError and unusable checkpoints
        print(f"error: {e}", file=sys.stderr)
        return 3
    return 0
