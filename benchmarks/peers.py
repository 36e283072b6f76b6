"""jaxskills vs peers at one identical config, side by side in one process, one table of ratios.

    python -m benchmarks.peers --env halfcheetah --backend spring --num-envs 256 --batch-size 256 \
        --utd 0.25 --hidden 256,256 --num-skills 5 [--peers brax_sac,qdax_diayn,sb3_sac] [--json PATH]

XLA flags (--peer-flags): `ours` (default) runs every peer under the flags `jaxskills.cli_setup()` sets
(CONCURRENT command-buffer scheduling, WHILE/CONDITIONAL command buffers), so the ratio is of the
code alone; `own` runs each peer in its own process under the XLA_FLAGS this process started with
(brax's SAC too), i.e. what a user of that peer gets out of the box.

Peers (installed apart from the package: benchmarks/requirements-peers.txt):
- brax_sac: brax 0.14.2's own SAC trainer. It calls `jax.device_put_replicated`, removed in
  jax 0.10; `_shim_device_put_replicated` restores that one function (stack the PyTree once per
  device), nothing else of brax is touched. Throughput is brax's own `training/sps` (env steps per
  second of training, evaluation and compile excluded), the median over epochs after the first.
- qdax_diayn: QDax's DIAYN (only if `qdax` imports; it pins its own jax, so use a separate venv:
  $QDAX_PYTHON, with $QDAX_PYTHONPATH as its PYTHONPATH if set).
- sb3_sac: Stable-Baselines3's SAC (PyTorch, CPU) on gymnasium's MuJoCo HalfCheetah-v5, in its own
  venv ($SB3_PYTHON): what a PyTorch user would run, not the same physics as brax's backends.
Ours: benchmarks.steps_per_sec.measure (fused step, compile excluded) with DIAYN and the same
backend, num_envs, batch, updates per env step and network sizes (DIAYN also trains its
discriminator, brax's SAC does not).
"""
from __future__ import annotations

from benchmarks.common import add_config_args, hidden_of

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import jax
import jax.numpy as jnp


def _shim_device_put_replicated():
    if hasattr(jax, "device_put_replicated"):
        return False

    def device_put_replicated(x, devices):
        return jax.tree.map(lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x)

    jax.device_put_replicated = device_put_replicated
    return True


def brax_sac(a, hidden):
    if a.peer_flags == "own" and a.only_peer != "brax_sac":  # in a process of its own, under the user's flags
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        cmd = [sys.executable, "-m", "benchmarks.peers", *_without_json(a.argv), "--only-peer", "brax_sac"]
        return _run_runner("brax_sac", None, [], a, os.environ.get("PYTHONPATH"), cmd=cmd, cwd=root)
    from brax import envs
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac
    import functools

    shim = _shim_device_put_replicated()
    env = envs.get_environment(a.env, backend=a.backend)
    sps, t0 = [], time.time()
    stamps = []

    def progress(step, m):
        stamps.append((step, time.time() - t0))
        if "training/sps" in m:
            sps.append(float(m["training/sps"]))

    upd = int(round(a.utd * a.num_envs))
    steps = a.peer_steps
    sac.train(environment=env, num_timesteps=steps, episode_length=a.episode_length, num_envs=a.num_envs,
              num_eval_envs=16, batch_size=a.batch_size, grad_updates_per_step=upd, num_evals=a.peer_epochs + 1,
              min_replay_size=max(a.batch_size, 8192), max_replay_size=100_000, learning_rate=3e-4,
              discounting=0.99, tau=0.01,
              network_factory=functools.partial(sac_networks.make_sac_networks, hidden_layer_sizes=hidden),
              progress_fn=progress, seed=0)
    later = sps[1:] or sps
    return {"env_steps_per_sec": statistics.median(later) if later else float("nan"),
            "sps_per_epoch": sps, "shim_device_put_replicated": shim, "grad_updates_per_step": upd,
            "progress": stamps}


def _without_json(argv):
    out, skip = [], False
    for x in argv:
        if skip:
            skip = False
        elif x == "--json":
            skip = True
        elif not x.startswith("--json="):
            out.append(x)
    return out


def peer_env(a, pythonpath=None) -> dict:
    """The environment of a peer's process: jaxskills' PYTHONPATH removed (or replaced by
    `pythonpath`); under --peer-flags own, XLA_FLAGS as this process started (before
    jaxskills.cli_setup() added its defaults) and JAXSKILLS_XLA_DEFAULTS=0."""
    from jaxskills import xla

    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # keep jaxskills' venv out
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    if a.peer_flags == "own":
        env["XLA_FLAGS"], env["JAXSKILLS_XLA_DEFAULTS"] = xla.user_flags(), "0"
    return env


def _run_runner(name, py, args, a, pythonpath=None, cmd=None, cwd=None):
    """Run benchmarks/<name>.py under another venv's python `py` (or `cmd`) in `peer_env` and
    return its last stdout line as a dict with env_steps_per_sec."""
    script = os.path.join(os.path.dirname(os.path.abspath(__file__)), f"{name}.py")
    cmd = cmd or [py, script, *[str(x) for x in args]]
    env = peer_env(a, pythonpath)
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd)
    lines = [x for x in p.stdout.strip().splitlines() if x.strip()]
    err = [x for x in p.stderr.strip().splitlines() if x.strip()]
    if p.returncode != 0 or not lines:
        raise RuntimeError(f"{name}.py exited {p.returncode}: {err[-1] if err else '(no stderr)'}")
    try:
        r = json.loads(lines[-1])
    except json.JSONDecodeError:
        raise RuntimeError(f"{name}.py printed no JSON: {err[-1] if err else lines[-1]}")
    if "env_steps_per_sec" not in r:
        raise RuntimeError(f"{name}.py JSON lacks env_steps_per_sec: {lines[-1][:200]}")
    r["cmd"] = cmd
    r["python"] = py or cmd[0]
    r["xla_flags"] = env.get("XLA_FLAGS", "")
    return r


def qdax_diayn(a, hidden):
    """QDax 0.5.0's DIAYN via benchmarks/qdax_diayn.py, in a subprocess under $QDAX_PYTHON (QDax pins
    its own jax, so it lives in its own venv). QDax assigns one fixed skill per env, so num_envs is
    rounded to a multiple of num_skills; updates per iteration = round(utd * num_envs)."""
    k = a.num_skills
    n = max(k, int(round(a.num_envs / k)) * k)
    args = ["--env", a.env, "--backend", a.backend, "--num-envs", n, "--num-skills", k,
            "--batch-size", a.batch_size, "--grad-updates-per-step", int(round(a.utd * n)),
            "--hidden", ",".join(str(x) for x in hidden), "--episode-length", a.episode_length,
            "--steps", a.peer_steps, "--warmup-steps", max(a.batch_size, 8192),
            "--buffer-size", 100_000, "--iters-per-call", a.iters_per_chunk]
    # $QDAX_PYTHONPATH: e.g. wheels unpacked with --target on a GPU machine
    return _run_runner("qdax_diayn", os.environ.get("QDAX_PYTHON", "/tmp/qdaxenv/bin/python"), args, a,
                       os.environ.get("QDAX_PYTHONPATH"))


def sb3_sac(a, hidden):
    """Stable-Baselines3 SAC (PyTorch, CPU) via benchmarks/sb3_sac.py, in a subprocess under
    $SB3_PYTHON. Its env is gymnasium's HalfCheetah-v5, i.e. MuJoCo's C physics stepped on the CPU
    one env after another (DummyVecEnv), not brax's spring backend: this is what a PyTorch user would
    run at the same num_envs, batch, updates per env step (round(utd * num_envs) updates per
    vectorized step), network sizes, warm-up and buffer, not an identical-physics comparison
    (--env and --backend do not apply). Warm-up (random actions, no updates) is untimed. Torch
    threads: $SB3_THREADS (default 2); more threads than free cores makes torch's updates crawl."""
    args = ["--num-envs", a.num_envs, "--batch-size", a.batch_size,
            "--gradient-steps", int(round(a.utd * a.num_envs)), "--hidden", ",".join(str(x) for x in hidden),
            "--episode-length", a.episode_length, "--steps", a.peer_steps,
            "--learning-starts", max(a.batch_size, 8192), "--buffer-size", 100_000,
            "--threads", os.environ.get("SB3_THREADS", "2")]  # torch threads: 2 = this CPU's cores
    return _run_runner("sb3_sac", os.environ.get("SB3_PYTHON", "/tmp/sb3env/bin/python"), args, a)


PEERS = {"brax_sac": brax_sac, "qdax_diayn": qdax_diayn, "sb3_sac": sb3_sac}


def parse_args(argv=None):
    """The command line (a.argv: the arguments as given, for a peer's child process)."""
    from benchmarks.steps_per_sec import add_field_args

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(p, algo=False)
    p.add_argument("--iters-per-chunk", type=int, default=200)
    p.add_argument("--peers", default="brax_sac")
    p.add_argument("--peer-steps", type=int, default=600_000, help="env steps of each peer run")
    p.add_argument("--peer-epochs", type=int, default=4)
    add_field_args(p)  # ours: --sac-pass, and Config fields --flat-params, --schedule, --set FIELD=VALUE (defaults: the config's)
    p.add_argument("--peer-flags", choices=("ours", "own"), default="ours",
                   help="XLA flags of the peers: ours (those jaxskills.cli_setup() sets, for all) or own (the XLA_FLAGS "
                        "this process started with, each peer in its own process: what its users get)")
    p.add_argument("--only-peer", choices=tuple(PEERS), default=None,
                   help="run just this peer here and print its result as one JSON line (--peer-flags own uses it)")
    p.add_argument("--json", default=None)
    a = p.parse_args(argv)
    a.argv = list(sys.argv[1:] if argv is None else argv)
    return a


def main(argv=None):
    from benchmarks.steps_per_sec import bench_config, field_overrides, measure, with_fields

    a = parse_args(argv)
    h = hidden_of(a)
    if a.only_peer:
        r = PEERS[a.only_peer](a, h)
        r = {**r, "xla_flags": os.environ.get("XLA_FLAGS", "")}
        print(json.dumps(r), flush=True)
        return r
    cfg = bench_config(a.env, a.backend, "diayn", a.num_envs, a.num_skills, a.batch_size, a.utd, h,
                       a.episode_length, a.iters_per_chunk, min_replay=max(a.batch_size, 8192))
    ours = measure(with_fields(cfg, field_overrides(a)), chunks=3, sac_pass=a.sac_pass)
    rows = {"jaxskills_diayn": ours["env_steps_per_sec"]}
    out = {"config": {k: v for k, v in vars(a).items() if k != "argv"}, "device": str(jax.devices()[0]), "ours": ours, "peers": {},
           "xla_flags": os.environ.get("XLA_FLAGS", "")}
    # each result as soon as it is in (a run cut by a time limit keeps what it measured)
    print(f"jaxskills_diayn {ours['env_steps_per_sec']:,.0f} env steps/s", flush=True)
    _save(out, a.json)
    for name in [x for x in a.peers.split(",") if x]:
        try:
            r = PEERS[name](a, h)
        except Exception as e:  # a peer that can't run is reported, not fatal
            r = {"error": f"{type(e).__name__}: {e}"}
        out["peers"][name] = r
        if "env_steps_per_sec" in r:
            r.setdefault("xla_flags", os.environ.get("XLA_FLAGS", ""))  # in this process: ours
            rows[name] = r["env_steps_per_sec"]
            print(f"{name} {r['env_steps_per_sec']:,.0f} env steps/s", flush=True)
        _save(out, a.json)
    print(f"{'who':18s} {'env steps/s':>12s} {'ours / who':>10s}   ({out['device']}; peers under {a.peer_flags} XLA flags)")
    for k, v in rows.items():
        print(f"{k:18s} {v:12,.0f} {rows['jaxskills_diayn'] / v:10.2f}")
    for k, r in out["peers"].items():
        if "error" in r:
            print(f"{k:18s} not measured: {r['error']}")
    return out


def _save(out, path):
    if path:
        with open(path + ".tmp", "w") as f:
            json.dump(out, f, indent=1)
        os.replace(path + ".tmp", path)


if __name__ == "__main__":
    from jaxskills import cli_setup

    cli_setup()
    main()
