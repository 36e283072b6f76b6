"""Kernels per training iteration and per gradient update, read from the compiled program.

    python -m benchmarks.hlo_kernels --env halfcheetah --backend spring --num-envs 256 --utd 0.25

On a GPU each top-level instruction of a computation that is not control flow or bookkeeping (a
fusion, a cuBLAS custom call, a copy, ...) is one kernel launch; where a step is launch-bound its
time is about (kernels × launch cost). Where independent kernels run side by side (CONCURRENT
command buffers) the bound is the critical path instead: the longest chain of dependent kernels
through a loop body (`path_of`; a nested loop counts its body's path × its trips, a
conditional its longest branch). Compiles the trainer's chunk, finds the while loops in the
optimised HLO and prints the update loop's body (the scan over an iteration's updates after the
first, found by its trip count U − 1), then the other loops with the most kernels, each with a
breakdown by kind. A kernel count, not a timing. `--hlo FILE` reads a stored program instead (a
GPU dump read on the CPU), e.g. the stored H100 program of 2026-12-15 (trainer of commit 688959b):
97 kernels a trip, 54 (27 an update) on the path:

    python -m benchmarks.hlo_kernels --env halfcheetah --backend spring --num-envs 256 --utd 0.25 \
      --batch-size 256 --hidden 256,256 --num-skills 5 --sac-pass one --flat-params --unroll 2 \
      --path --hlo docs/results/h100-2026-12-15/hlo14_5.txt.gz
"""
from __future__ import annotations

import argparse
import collections
import gzip
import re

import jax

from benchmarks.common import add_config_args, add_update_args, emit, hidden_of, trainer, update_knobs
from jaxskills.train import step

FREE = {"parameter", "constant", "get-tuple-element", "tuple", "bitcast", "while", "conditional",
        "call", "after-all", "opt-barrier", "partition-id", "replica-id"}
_INSTR = re.compile(r"^\s*(ROOT\s+)?%?[\w.\-]+\s*=\s*(.+?)\s+([\w\-]+)\((.*)$")


def computations(hlo: str) -> dict:
    """{name: [instruction lines]} of an HLO module's text."""
    comps, name = {}, None
    for line in hlo.splitlines():
        m = re.match(r"^(ENTRY\s+)?%?([\w.\-]+)\s*(\(.*\))?.*\{\s*$", line)
        if m and not line.startswith(" "):
            name = m.group(2)
            comps[name] = []
        elif name and line.strip() == "}":
            name = None
        elif name:
            comps[name].append(line)
    return comps


def kernels(lines) -> collections.Counter:
    """Kernel launches in one computation, by kind (fusion kind or custom-call target)."""
    c = collections.Counter()
    for line in lines:
        m = _INSTR.match(line)
        if not m:
            continue
        op = m.group(3)
        if op in FREE:
            continue
        if op == "fusion":
            k = re.search(r"kind=(\w+)", line)
            c["fusion:" + (k.group(1) if k else "?")] += 1
        elif op == "custom-call":
            t = re.search(r'custom_call_target="([^"]+)"', line)
            c["custom-call:" + (t.group(1) if t else "?")] += 1
        else:
            c[op] += 1
    return c


_NAME = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=")


def _while_of(line):
    """(body computation name or None, known trip count or None) of a `while` instruction's line."""
    b = re.search(r"body=%?([\w.\-]+)", line)
    n = re.search(r'known_trip_count"?:\{"n":"(\d+)"', line)
    return (b.group(1) if b else None), (int(n.group(1)) if n else None)


def path_of(comps, name, memo=None):
    """(critical path, its chain) of computation `name`: the kernels on the longest chain of
    dependent kernels (parameter to any output; a kernel counts 1, bookkeeping 0, a while loop its
    body's path × its known trips (1 if unknown), a conditional its longest branch, a call its
    callee's path), and that chain as [(instruction, op, kernels it adds, op_name tail)], first to
    last, nested loops and conditionals as one entry each."""
    memo = {} if memo is None else memo
    if name in memo:
        return memo[name]
    memo[name] = (0, [])  # (a cycle can't happen in HLO; guards a malformed text)
    depth, prev, info = {}, {}, {}
    for line in comps.get(name, []):
        m, n = _INSTR.match(line), _NAME.match(line)
        if not (m and n):
            continue
        op, args = m.group(3), m.group(4)
        preds = [x for x in re.findall(r"%([\w.\-]+)", args) if x in depth]
        if op == "while":
            body, trips = _while_of(line)
            w = path_of(comps, body, memo)[0] * (trips or 1) if body else 0
        elif op == "conditional":
            br = re.findall(r"(?:true_computation|false_computation)=%?([\w.\-]+)", line)
            br += re.findall(r"%([\w.\-]+)", (re.search(r"branch_computations=\{([^}]*)\}", line) or [None, ""])[1])
            w = max([path_of(comps, c, memo)[0] for c in br] or [0])
        elif op == "call":
            c = re.search(r"to_apply=%?([\w.\-]+)", line)
            w = path_of(comps, c.group(1), memo)[0] if c else 0
        else:
            w = 0 if op in FREE else 1
        x = n.group(1)
        prev[x] = max(preds, key=depth.get) if preds else None
        depth[x] = (depth[prev[x]] if prev[x] else 0) + w
        meta = re.search(r'op_name="([^"]*)"', line)
        info[x] = (op, w, meta.group(1).split("/")[-1] if meta else "")
    if not depth:
        memo[name] = (0, [])
        return memo[name]
    end, chain = max(depth, key=depth.get), []
    while end:
        if info[end][1]:
            chain.append((end, *info[end]))
        end = prev[end]
    memo[name] = (depth[max(depth, key=depth.get)], chain[::-1])
    return memo[name]


def loop_bodies(comps) -> list:
    """(body name, kernel Counter, trip count or None) of every while loop, in the order found."""
    out = []
    for lines in comps.values():
        for line in lines:
            if " while(" in line:
                body, trips = _while_of(line)
                if body in comps:
                    out.append((body, kernels(comps[body]), trips))
    return out


def main(argv=None):
    from benchmarks.steps_per_sec import bench_config

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(p)
    add_update_args(p)
    p.add_argument("--top", type=int, default=4, help="loops to list, the most kernels first")
    p.add_argument("--dump", default=None, help="also write the optimised HLO text here")
    p.add_argument("--hlo", default=None,
                   help="read the optimised HLO from this file (a --dump, .gz too, e.g. one a GPU call "
                        "brought back) instead of compiling; the other flags must be the dump's (a GPU dump: "
                        "--unroll 2 unless --schedule interleave, as a GPU trainer unrolls)")
    p.add_argument("--path", action="store_true", help="also list the update loop's critical path, kernel by kernel")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    h = hidden_of(a)
    cfg = bench_config(a.env, a.backend, a.algo, a.num_envs, a.num_skills, a.batch_size, a.utd, h,
                       a.episode_length, iters_per_chunk=10)
    tr = trainer(cfg, **update_knobs(a))
    chunk = tr.chunk
    if a.hlo:
        with (gzip.open if a.hlo.endswith(".gz") else open)(a.hlo, "rt") as f:
            hlo = f.read()
    else:
        hlo = chunk.lower(tr.fill(tr.init())[0]).compile().as_text()
    if a.dump:
        with open(a.dump, "w") as f:
            f.write(hlo)
    comps = computations(hlo)
    bodies = loop_bodies(comps)
    out = {"device": f"read from {a.hlo}" if a.hlo else str(jax.devices()[0]), "algo": a.algo, "sac_one_pass": a.sac_pass == "one",
           "flat_params": tr.sac.flat, "schedule": tr.schedule, "loops": []}
    # the update loop: the scan over an iteration's updates after the first (U − 1 updates, in
    # (U − 1) // u trips of u updates each when unrolled ×u; the remainder runs outside the loop)
    U, u = tr.updates_per_iter, tr.update_unroll
    first, extra = (U - 1) // u, ""
    trips = {first, U // u}
    if tr.schedule == "interleave":  # S trips of k updates and one physics substep each
        first = tr.venv.n_substeps
        u, trips, extra = step.interleave_per_substep(tr.spec), {first}, " + 1 physics substep"
    # (U − 1 first: a physics loop may also take U trips, e.g. spring's substeps)
    bodies.sort(key=lambda b: (b[2] != first, b[2] not in trips, -sum(b[1].values())))
    out["update_unroll"] = u
    for name, c, n in bodies[:a.top]:
        upd, k = n in trips, sum(c.values())
        cp, chain = path_of(comps, name)
        row = {"body": name, "update_loop": upd, "trips": n, "kernels": k, "critical_path": cp,
               "by_kind": dict(c.most_common())}
        if upd:
            row["kernels_per_update"] = k / u
            row["critical_path_per_update"] = cp / u
            row["path"] = [f"{op}:{what}" if what else op for _, op, _, what in chain]
        out["loops"].append(row)
        what = f"the update loop ({u} updates{extra} a trip)" if upd else name[:40]
        print(f"{k:5d} kernels in {what} ({n} trips), {cp} on its critical path: "
              + ", ".join(f"{k} {v}" for k, v in c.most_common(8)))
        if upd and a.path:
            for i, (x, op, w, what) in enumerate(chain):
                print(f"  {i + 1:3d} {op:12s} {x[:36]:36s} {what}" + (f" (+{w})" if w > 1 else ""))
    return emit(out, a.json)


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
