"""One entry point for the benchmarks: named suites, each sized to one 10-minute GPU job.

    python -m benchmarks.run --suite peers --out DIR        # logs and JSON under DIR
    python -m benchmarks.run --list                         # the suites and their commands
    python -m benchmarks.run --suite smoke --out DIR --tiny # CPU-sized (the test; not a measurement)

Each step of a suite runs as its own process (XLA_FLAGS are per process), under a time limit,
with its output in DIR/<step>.log and its result, where the module writes one, in
DIR/<step>.json; DIR/suite.json lists every step with its command, exit status and seconds, and
is rewritten after each step, so a job cut by its limit keeps what finished. The steps call the
modules of this folder (steps_per_sec, peers, sweep, hlo_kernels) and the experiments; every
setting is a `Config` field (docs/PERFORMANCE.md says which suite measured which number).

Suites (GPU sizes; the peer config is halfcheetah `spring`, 256 envs, batch 256, UTD 0.25, 256x256):
  smoke    VIC, VALOR and 2 vmapped DIAYN seeds train a few intervals with `--preset fast` at 64 envs
  peers    ours vs brax's SAC and QDax's DIAYN at the peer config, 5 and 50 skills
  seeds    8 seeds vmapped vs one: the paper's setting (1 env, 1 update per step) and the peer config
  sweep    env steps/s vs num_envs (1 ... 8192) and num_skills (5, 50, 100), as a `fast` run trains
  run-10m  the 10M-step DIAYN run at the peer sizes, 50 skills, as a user runs it (`--preset fast`)
  kernels  kernels and critical path per update of the compiled program (5 and 50 skills)
  objectives  DIAYN, METRA, LSD and DADS in the same fused step at the peer config, 10 skills, as
           env steps/s and ratios to DIAYN's (on the CPU: python -m benchmarks.objectives)
The peers suite needs brax's SAC (installed with jaxskills) and, for QDax, $QDAX_PYTHON
(benchmarks/requirements-peers.txt, benchmarks/qdax_wheels.sh).
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time

PEER = ["--env", "halfcheetah", "--backend", "spring", "--num-envs", "256", "--batch-size", "256",
        "--utd", "0.25", "--hidden", "256,256"]
# the same, CPU-sized: what --tiny runs (compiles in seconds, measures nothing of record)
TINY = ["--env", "maze_open", "--backend", "generalized", "--num-envs", "8", "--batch-size", "32",
        "--utd", "0.25", "--hidden", "16,16", "--episode-length", "50"]


def _exp(algo, run_dir, *extra):
    return ["experiments.run", "--algo", algo, *extra, "--run-dir", run_dir, "--overwrite"]


def suite_smoke(out, tiny):
    if tiny:
        a = ["--env", "maze_open", "--num-envs", "8", "--total-steps", "800", "--log-every", "400",
             "--checkpoint-every", "0", "--eval-episodes", "1", "--hidden", "16,16", "--disc-hidden", "16,16",
             "--batch-size", "32", "--min-replay", "64"]
        return [("smoke_diayn", _exp("diayn", os.path.join(out, "smoke_diayn"), *a), 300)]
    a = ["--preset", "fast", "--num-envs", "64", "--total-steps", "20000",
         "--log-every", "10000", "--checkpoint-every", "0", "--eval-episodes", "1"]
    return [(f"smoke_{name}", [f"experiments.{algo}_halfcheetah", *_exp(algo, os.path.join(out, f"smoke_{name}"), *a, *x)[3:]],
             limit) for name, algo, x, limit in (("vic", "vic", (), 200), ("valor", "valor", (), 220),
                                                 ("seeds", "diayn", ("--num-seeds", "2"), 150))]


def suite_peers(out, tiny):
    cfg, steps = (TINY, ["--peer-steps", "2000", "--peer-epochs", "1", "--iters-per-chunk", "10"]) if tiny else \
        (PEER, ["--peer-steps", "200000", "--peer-epochs", "2"])
    peers = "brax_sac" if tiny or not os.environ.get("QDAX_PYTHON") else "brax_sac,qdax_diayn"
    return [(f"peers_{k}skills", ["benchmarks.peers", *cfg, "--num-skills", str(k), "--schedule", "auto",
                                  "--peers", peers, *steps, "--json", os.path.join(out, f"peers_{k}skills.json")], 280)
            for k in (5, 50)]


def suite_seeds(out, tiny):
    if tiny:
        return [("seeds_tiny", ["benchmarks.steps_per_sec", *TINY, "--num-skills", "4", "--iters-per-chunk", "10",
                                "--chunks", "1", "--num-seeds", "2", "--json", os.path.join(out, "seeds_tiny.json")], 300)]
    paper = ["--env", "halfcheetah", "--backend", "spring", "--num-envs", "1", "--batch-size", "128", "--utd", "1",
             "--hidden", "300,300", "--num-skills", "50", "--iters-per-chunk", "1000", "--chunks", "2"]
    return [("seeds_paper", ["benchmarks.steps_per_sec", *paper, "--num-seeds", "8",
                             "--json", os.path.join(out, "seeds_paper.json")], 280),
            ("seeds_peer", ["benchmarks.steps_per_sec", *PEER, "--num-skills", "50", "--schedule", "auto",
                            "--num-seeds", "8", "--json", os.path.join(out, "seeds_peer.json")], 280)]


def suite_sweep(out, tiny):
    if tiny:
        return [("sweep_envs", ["benchmarks.sweep", "--axis", "num_envs", "--values", "4,8", *TINY[:4], "--batch-size",
                                "32", "--hidden", "16,16", "--episode-length", "50", "--num-skills", "4",
                                "--steps-per-chunk", "80", "--chunks", "1", "--out", os.path.join(out, "sweep_envs")], 300)]
    common = ["--fast", "--env", "halfcheetah", "--backend", "spring", "--batch-size", "256", "--utd", "0.25",
              "--hidden", "256,256"]
    return [("sweep_envs_small", ["benchmarks.sweep", *common, "--axis", "num_envs", "--values", "1,16", "--num-skills",
                                  "50", "--steps-per-chunk", "4096", "--out", os.path.join(out, "sweep_envs_small")], 120),
            ("sweep_envs", ["benchmarks.sweep", *common, "--axis", "num_envs", "--values", "256,2048,8192", "--num-skills",
                            "50", "--steps-per-chunk", "65536", "--out", os.path.join(out, "sweep_envs")], 220),
            ("sweep_skills", ["benchmarks.sweep", *common, "--axis", "num_skills", "--values", "5,50,100", "--num-envs",
                              "256", "--steps-per-chunk", "25600", "--out", os.path.join(out, "sweep_skills")], 180),
            ("sweep_envs_all", ["benchmarks.sweep", "--axis", "num_envs", "--merge",
                                os.path.join(out, "sweep_envs_small.json") + "," + os.path.join(out, "sweep_envs.json"),
                                "--out", os.path.join(out, "sweep_envs_all")], 20)]


def suite_run_10m(out, tiny):
    run_dir = os.path.join(out, "run10m")
    if tiny:
        a = ["--env", "maze_open", "--num-envs", "8", "--total-steps", "800", "--log-every", "400", "--hidden", "16,16",
             "--disc-hidden", "16,16", "--batch-size", "32", "--min-replay", "64"]
    else:
        a = ["--env", "halfcheetah", "--preset", "fast", "--backend", "spring", "--num-envs", "256", "--utd", "0.25",
             "--batch-size", "256", "--num-skills", "50", "--hidden", "256,256", "--disc-hidden", "256,256",
             "--total-steps", "10000000", "--buffer-size", "1000000", "--log-every", "256000"]
    cmd = _exp("diayn", run_dir, *a, "--checkpoint-every", "0", "--eval-episodes", "1")
    return [("run10m", ["experiments.diayn_halfcheetah", *cmd[5:]] if not tiny else cmd, 560)]


def suite_kernels(out, tiny):
    cfg = TINY if tiny else PEER
    return [(f"kernels_{k}skills", ["benchmarks.hlo_kernels", *cfg, "--num-skills", str(k), "--sac-pass", "separate",
                                    "--flat-params", "--path", "--json", os.path.join(out, f"kernels_{k}skills.json")], 240)
            for k in ((4,) if tiny else (5, 50))]


def suite_objectives(out, tiny):
    """Each objective's fused step beside DIAYN's, in one process (benchmarks/objectives.py)."""
    if tiny:
        return [("objectives_tiny", ["benchmarks.objectives", *TINY, "--num-skills", "4", "--iters-per-chunk", "10",
                                     "--chunks", "1", "--json", os.path.join(out, "objectives_tiny.json")], 300)]
    return [("objectives_peer", ["benchmarks.objectives", *PEER, "--num-skills", "10", "--iters-per-chunk", "200",
                                 "--chunks", "3", "--json", os.path.join(out, "objectives_peer.json")], 280)]


SUITES = {"smoke": suite_smoke, "peers": suite_peers, "seeds": suite_seeds, "sweep": suite_sweep,
          "run-10m": suite_run_10m, "kernels": suite_kernels, "objectives": suite_objectives}


def run_suite(name, out, tiny=False, timeout_scale=1.0):
    os.makedirs(out, exist_ok=True)
    summary = {"suite": name, "tiny": tiny, "steps": [], "xla_flags": os.environ.get("XLA_FLAGS", "")}
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = {**os.environ, "PYTHONUNBUFFERED": "1",
           "PYTHONPATH": os.pathsep.join(x for x in (here, os.environ.get("PYTHONPATH")) if x)}
    for step, argv, limit in SUITES[name](out, tiny):
        cmd = [sys.executable, "-m", *argv]
        log = os.path.join(out, f"{step}.log")
        t0 = time.time()
        with open(log, "w") as f:
            f.write(f"### {shlex.join(['python', '-m', *argv])}\n")
            f.flush()
            try:
                rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env, cwd=here,
                                    timeout=limit * timeout_scale).returncode
            except subprocess.TimeoutExpired:
                rc = 124
                f.write(f"\n### stopped at its {limit * timeout_scale:.0f} s limit\n")
        row = {"step": step, "command": shlex.join(["python", "-m", *argv]), "rc": rc,
               "seconds": round(time.time() - t0, 1), "log": log}
        summary["steps"].append(row)
        print(f"{step}: rc {rc} in {row['seconds']:.0f} s ({log})", flush=True)
        with open(os.path.join(out, "suite.json"), "w") as f:
            json.dump(summary, f, indent=1)
    return summary


def main(argv=None):
    from jaxskills import cli_setup

    cli_setup()  # XLA's GPU defaults for every step (inherited), unless JAXSKILLS_XLA_DEFAULTS=0
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--suite", choices=tuple(SUITES))
    p.add_argument("--out", default=None, help="folder for the logs and JSON (created)")
    p.add_argument("--tiny", action="store_true", help="CPU-sized steps: checks the suite runs, measures nothing")
    p.add_argument("--timeout-scale", type=float, default=1.0, help="multiply every step's time limit")
    p.add_argument("--list", action="store_true", help="print each suite's commands and exit")
    a = p.parse_args(argv)
    if a.list:
        for name, fn in SUITES.items():
            print(f"{name}:")
            for step, argv_, limit in fn(a.out or "DIR", a.tiny):
                print(f"  {step} ({limit} s): python -m {shlex.join(argv_)}")
        return 0
    if not a.suite or not a.out:
        p.error("give --suite NAME and --out DIR (or --list)")
    s = run_suite(a.suite, a.out, a.tiny, a.timeout_scale)
    return 0 if all(r["rc"] == 0 for r in s["steps"]) else 1


if __name__ == "__main__":
    sys.exit(main())
