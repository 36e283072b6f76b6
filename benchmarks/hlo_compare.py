"""Size and op counts of the lowered training program of the `fast` preset, on any backend.

    python -m benchmarks.hlo_compare [--env halfcheetah] [--json PATH]

With no GPU to time on, this is how a change to the trainer is checked for what it does to the
GPU program: the program is lowered (not compiled) with the GPU's choices forced (one parameter
vector per network, the update loop unrolled by 2, the env's substeps inside the update loop,
no readiness check), and its StableHLO text measured: characters, lines, and the count of each
op (`stablehlo.while`, `stablehlo.case`, `stablehlo.dot_general`, ...). Run it before and after.

The trainer before its fill-up scan (commit adcdb9e) gave, on the CPU, for halfcheetah (the
cond-less program past min_replay, `_chunk(static_ready=True)`): 1,668,991 characters, 18,154
lines, 17,671 ops, 17 `stablehlo.while`, 1 `stablehlo.case`, 427 `stablehlo.dot_general`.
"""
from __future__ import annotations

import argparse
import collections
import re

import jax

from benchmarks.common import emit


def lowered_text(env: str) -> tuple:
    import dataclasses

    from jaxskills.train.config import make_config
    from jaxskills.train.trainer import Trainer, Tuning

    # the GPU's choices: flat parameters, the update loop unrolled by 2, --schedule interleave
    cfg = dataclasses.replace(make_config("fast", env), flat_params=True, schedule="interleave")
    tr = Trainer(cfg, Tuning(update_unroll=2))
    ts = jax.eval_shape(tr.init)
    return tr.chunk.lower(ts).as_text(), {"schedule": tr.schedule, "update_unroll": tr.update_unroll}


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
