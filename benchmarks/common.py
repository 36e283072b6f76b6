"""Small pieces the benchmark scripts share."""
from __future__ import annotations

import json


def emit(result: dict, path: str | None = None, echo: bool = True) -> dict:
    """Print `result` as one JSON line (echo) and write it to `path` (if given); returns it."""
    if echo:
        print(json.dumps(result))
    if path:
        with open(path, "w") as f:
            json.dump(result, f, indent=1)
    return result


def add_config_args(p, *, backend="spring", num_envs=256, num_skills=5, utd=0.25, episode_length=1000,
                    algo: bool = True):
    """The training-config flags every benchmark takes (each script sets its own defaults)."""
    p.add_argument("--env", default="halfcheetah")
    p.add_argument("--backend", default=backend)
    if algo:
        p.add_argument("--algo", default="diayn")
    p.add_argument("--num-envs", type=int, default=num_envs)
    p.add_argument("--num-skills", type=int, default=num_skills)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--utd", type=float, default=utd)
    p.add_argument("--hidden", default="256,256", help="hidden layer sizes, e.g. 256,256")
    p.add_argument("--episode-length", type=int, default=episode_length)


def add_update_args(p):
    """How the training program is laid out (the defaults are the trainer's)."""
    from benchmarks.sac_one_pass import SAC_PASSES
    from jaxskills.train.config import SCHEDULES

    p.add_argument("--sac-pass", choices=SAC_PASSES, default="separate",
                   help="SAC's losses one by one (the trainer's) or in one forward/backward pass "
                        "(benchmarks/sac_one_pass.py)")
    p.add_argument("--flat-params", action="store_true",
                   help="each network's parameters as one vector (one Adam kernel per network)")
    p.add_argument("--unroll", type=int, default=None,
                   help="updates per trip of the update loop (default: the trainer's, 2 on a GPU, 1 on the CPU)")
    p.add_argument("--schedule", choices=SCHEDULES, default=None,
                   help="an iteration's order (Config.schedule; default: the config's)")


def update_knobs(a) -> dict:
    """`add_update_args`' flags as `trainer`'s (and `steps_per_sec.measure`'s) keyword arguments."""
    return dict(sac_pass=a.sac_pass, flat_params=a.flat_params or None, unroll=a.unroll, schedule=a.schedule)


def trainer(cfg, sac_pass: str = "separate", flat_params=None, unroll=None, schedule=None):
    """A Trainer for cfg with the layout knobs applied (None keeps cfg's); sac_pass "one": SAC's
    losses in one pass (benchmarks/sac_one_pass.py)."""
    import dataclasses

    from benchmarks.sac_one_pass import use_one_pass
    from jaxskills.train.trainer import Trainer, Tuning

    kw = {k: v for k, v in dict(flat_params=flat_params, schedule=schedule).items() if v is not None}
    tr = Trainer(dataclasses.replace(cfg, **kw), Tuning(update_unroll=unroll))
    return use_one_pass(tr) if sac_pass == "one" else tr


def hidden_of(a) -> tuple:
    return tuple(int(x) for x in a.hidden.split(","))
