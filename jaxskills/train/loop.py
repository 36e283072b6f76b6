"""`train(cfg, run_dir)`: the host loop around the fused trainer.

Python runs only between logging intervals: one compiled call per interval, then metrics,
checkpoints and signals. The run dir holds config.json, run_info.json, metrics.jsonl, tb/,
checkpoints/ and (at the end) eval.json.
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import numpy as np

from jaxskills.train.checkpoint import Checkpointer
from jaxskills.train.config import Config, validate
from jaxskills.train.logging import MetricsLogger, Progress


class NonFiniteError(RuntimeError):
    pass


def config_dict(cfg: Config) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def load_config(run_dir: str) -> Config:
    with open(os.path.join(run_dir, "config.json")) as f:
        d = json.load(f)
    names = {f.name for f in dataclasses.fields(Config)}
    d = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names}
    return Config(**d)


def _run_info():
    import importlib.metadata as md

    vers = {}
    for p in ("jax", "jaxlib", "brax", "mujoco", "mujoco-mjx", "flax", "optax", "orbax-checkpoint", "numpy"):
        try:
            vers[p] = md.version(p)
        except md.PackageNotFoundError:
            vers[p] = None
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        commit = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=5).stdout.strip() or None
    except Exception:  # noqa: BLE001
        commit = None
    return {"versions": vers, "git_commit": commit, "devices": [str(d) for d in jax.devices()],
            "python": sys.version.split()[0], "argv": sys.argv}


def prepare_run_dir(run_dir: str, resume: bool, overwrite: bool) -> None:
    """Refuse to touch an existing run dir unless --resume or --overwrite."""
    exists = os.path.isdir(run_dir) and any(os.scandir(run_dir))
    if exists and not (resume or overwrite):
        raise FileExistsError(f"run dir {run_dir} exists: pass --resume {run_dir} to continue it "
                              f"or --overwrite to start again")
    if resume and not os.path.exists(os.path.join(run_dir, "config.json")):
        raise FileNotFoundError(f"--resume {run_dir}: no config.json there")
    if overwrite and exists and not resume:
        shutil.rmtree(run_dir)
    os.makedirs(run_dir, exist_ok=True)


def _to_py(tree):
    return jax.tree.map(lambda x: np.asarray(x).tolist(), jax.device_get(tree))


def train(cfg: Config, run_dir: str | None = None, resume: bool = False, overwrite: bool = False,
          quiet: bool = False, checkpoint_every: int = 0, keep_checkpoints: int = 3,
          checkpoint_buffer: bool = True, stop_after_chunks: int | None = None, trainer=None):
    """Train; returns (trainer, final TrainState, list of metric rows, eval dict).

    checkpoint_every: env steps between checkpoints (0: only at the end; rounded up to whole
    logging intervals). stop_after_chunks: test hook, stop (with a checkpoint) after that many."""
    from jaxskills.train.trainer import Trainer

    validate(cfg)
    cdict = config_dict(cfg)
    logger = ckpt = None
    if run_dir:
        prepare_run_dir(run_dir, resume, overwrite)
        if not resume:
            with open(os.path.join(run_dir, "config.json"), "w") as f:
                json.dump(cdict, f, indent=1)
        with open(os.path.join(run_dir, "run_info.json"), "w") as f:
            json.dump(_run_info(), f, indent=1)
    tr = trainer or Trainer(cfg)
    prog = Progress(tr.num_chunks * tr.steps_per_chunk, quiet)
    ts = tr.init()
    start_chunk = 0
    if run_dir:
        ckpt = Checkpointer(os.path.join(run_dir, "checkpoints"), keep_checkpoints, checkpoint_buffer)
        logger = MetricsLogger(run_dir)
        if resume:
            got = ckpt.restore_latest(ts, cdict, log=lambda m, file=None: print(m, file=sys.stderr))
            if got is None:
                if ckpt.steps():
                    raise RuntimeError(f"--resume {run_dir}: no usable checkpoint")
                logger.truncate_after(0)
            else:
                step, ts, _ = got
                start_chunk = step // tr.steps_per_chunk
                logger.truncate_after(step)
                prog.message(f"resumed {run_dir} at env step {step:,}")
    every = max(1, -(-checkpoint_every // tr.steps_per_chunk)) if checkpoint_every else None

    stop = {"sig": None}

    def handler(signum, frame):
        stop["sig"] = signum

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)} \
        if run_dir and _main_thread() else {}
    t_compile = time.time()
    chunk = tr.chunk.lower(ts).compile()
    t_compile = time.time() - t_compile
    prog.message(f"compiled the training step in {t_compile:.1f}s "
                 f"({tr.iters_per_chunk} iterations x {cfg.num_envs} envs per call)")
    rows = []
    last_saved = start_chunk
    try:
        prog.update(start_chunk * tr.steps_per_chunk, {})
        for c in range(start_chunk, tr.num_chunks):
            t0 = time.time()
            ts, m = chunk(ts)
            m = jax.device_get(m)
            dt = time.time() - t0
            steps = (c + 1) * tr.steps_per_chunk
            row = {"env_steps": steps, **{k: float(v) for k, v in m.items()},
                   "steps_per_sec": tr.steps_per_chunk / dt,
                   "updates_per_sec": float(m["updates"]) / dt, "time": time.time()}
            row["finite"] = bool(m["finite"])
            if not row["finite"]:
                bad = [k for k, v in m.items() if not np.isfinite(v)] or ["a parameter"]
                raise NonFiniteError(
                    f"non-finite {', '.join(bad)} in the interval ending at env step {steps:,}; "
                    f"stopped, last good checkpoint kept (step {last_saved * tr.steps_per_chunk:,})")
            rows.append(row)
            if logger:
                logger.log(row)
            prog.update(steps, row)
            final = c + 1 == tr.num_chunks
            halt = stop["sig"] is not None or (stop_after_chunks is not None and c + 1 - start_chunk >= stop_after_chunks)
            if ckpt and (final or halt or (every and (c + 1) % every == 0)):
                ckpt.save(steps, ts, cdict)
                last_saved = c + 1
            if halt and not final:
                prog.message(f"stopped at env step {steps:,}; checkpoint written; continue with --resume {run_dir}")
                return tr, ts, rows, None
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if logger:
            logger.close()
    ev = tr.evaluate(ts)
    ev.pop("pos", None)
    ev = _to_py(ev)
    ev["compile_seconds"] = t_compile
    if run_dir:
        with open(os.path.join(run_dir, "eval.json"), "w") as f:
            json.dump(ev, f)
        ckpt.close()
        prog.message(f"done: results in {run_dir} (config.json, metrics.jsonl, eval.json, tb/, checkpoints/)")
    return tr, ts, rows, ev


def _main_thread():
    import threading

    return threading.current_thread() is threading.main_thread()
