"""Small pieces the benchmark scripts share."""
from __future__ import annotations

import inspect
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
    """How the update is laid out (A/B knobs; the defaults are the trainer's)."""
    from jaxskills.train.config import SAC_PASSES

    p.add_argument("--sac-pass", choices=SAC_PASSES, default="auto",
                   help="SAC's losses one by one or in one forward/backward pass (auto: one by one, every backend)")
    p.add_argument("--flat-params", action="store_true",
                   help="each network's parameters as one vector (one Adam kernel per network)")
    p.add_argument("--unroll", type=int, default=None,
                   help="updates per trip of the update loop (default: the trainer's, 2 on a GPU, 1 on the CPU)")
    p.add_argument("--overlap", action="store_true",
                   help="the updates sample the buffer before this iteration's env step (Config.overlap)")
    p.add_argument("--interleave", action="store_true",
                   help="the env's physics substeps inside the update loop (Config.interleave; implies --overlap)")
    p.add_argument("--static-ready", action="store_true",
                   help="time chunks compiled without the per-iteration readiness cond (after warm-up; what a GPU run trains with past min_replay)")
    p.add_argument("--bias-in-dot", action="store_true",
                   help="each layer's bias inside its matmul, [1, x] [b; W] (Trainer.set_bias_in_dot; same parameters)")
    p.add_argument("--split-matmuls", action="store_true",
                   help="the critic's first layer (s W_s + a W_a + b) and the policy's output layer (mean, log-std) "
                        "as two matmuls each, no concatenation (Trainer.set_split_matmuls; same parameters)")
    p.add_argument("--no-join-disc", action="store_true",
                   help="the discriminator's own step, not a member of SAC's critic ensemble (one pass)")


def update_knobs(a) -> dict:
    """`add_update_args`' flags as `steps_per_sec.measure`'s keyword arguments (None: the trainer's)."""
    return dict(sac_pass=a.sac_pass, flat_params=a.flat_params or None, join_disc=not a.no_join_disc,
                unroll=a.unroll, overlap=a.overlap or None, interleave=a.interleave, static_ready=a.static_ready,
                bias_in_dot=a.bias_in_dot, split_matmuls=a.split_matmuls)


def set_knobs(tr, flat_params=None, join_disc=True, unroll=None, bias_in_dot=False, split_matmuls=False):
    """Apply the update-layout knobs to a built Trainer (before compiling); None keeps the trainer's."""
    if unroll is not None:  # else the trainer's (2 on a GPU, 1 on the CPU)
        tr.update_unroll = unroll
    if flat_params is not None:  # else the config's (--flat-params; flat on a GPU)
        tr.set_flat_params(flat_params)
    tr.join_disc = join_disc
    if bias_in_dot:  # each layer's bias inside its matmul
        tr.set_bias_in_dot(True)
    if split_matmuls:  # two matmuls where a layer's input or output gradient is concatenated
        tr.set_split_matmuls(True)


def layout_knobs(knobs: dict) -> dict:
    """The entries of `update_knobs`' dict that `set_knobs` takes (the rest are config-level)."""
    names = [n for n in inspect.signature(set_knobs).parameters if n != "tr"]
    return {n: knobs[n] for n in names}


def hidden_of(a) -> tuple:
    return tuple(int(x) for x in a.hidden.split(","))
