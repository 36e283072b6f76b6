"""Size and op counts of the lowered training program of the `fast` preset, on any backend.

    python -m benchmarks.hlo_compare [--env halfcheetah] [--json PATH]

With no GPU to time on, this is how a change to the trainer is checked for what it does to the
GPU program: the program is lowered (not compiled) with the GPU's choices forced (one parameter
vector per network, the update loop unrolled by 2, the env's substeps inside the update loop,
no readiness check), and its StableHLO text measured: characters, lines, and the count of each
op (`stablehlo.while`, `stablehlo.case`, `stablehlo.dot_general`, ...). Run it before and after.
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import re

import jax

from benchmarks.common import emit


def lowered_text(env: str) -> tuple:
    from jaxskills.train.config import make_config
    from jaxskills.train.trainer import Trainer

    cfg = dataclasses.replace(make_config("fast", env), flat_params=True)
    tr = Trainer(cfg)
    program, what = gpu_program(tr)
    ts = tr.init()
    return program.lower(ts).as_text(), what


def gpu_program(tr):
    """The jitted chunk a single-GPU run trains with past min_replay, built on this backend."""
    from functools import partial

    tr.update_unroll = 2
    tr.interleave_env = tr.interleave_ok()
    chunk = jax.jit(partial(tr._chunk, static_ready=True), donate_argnums=0)
    return chunk, {"interleave": tr.interleave_env, "update_unroll": tr.update_unroll}


def op_counts(text: str) -> dict:
    ops = collections.Counter(re.findall(r"\b(stablehlo\.[a-z_]+|func\.call|call)\b", text))
    return dict(sorted(ops.items()))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="halfcheetah")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    text, what = lowered_text(a.env)
    ops = op_counts(text)
    out = {"env": a.env, **what, "chars": len(text), "lines": text.count("\n"),
           "ops_total": sum(ops.values()), "ops": ops, "backend": jax.default_backend()}
    return emit(out, a.json)


if __name__ == "__main__":
    main()
