"""Atomic orbax checkpoints of the whole `TrainState` (networks, optimisers, replay buffer,
env and option states, PRNG keys, counters, curriculum), keeping the last K.

Orbax writes each step into a temporary directory and renames it when complete, so a crash
mid-save leaves the previous checkpoint as the newest valid one. A checkpoint that fails to
restore (truncated file, other config) is reported in one line and the previous one is tried.
"""
from __future__ import annotations

import json
import os
import sys

import jax
import orbax.checkpoint as ocp

from jaxskills.rl import replay


def _meta_keys(cfg_dict):
    # fields that may change on resume without changing what a checkpoint means
    skip = {"total_steps", "log_every", "eval_episodes", "preset"}
    return {k: v for k, v in cfg_dict.items() if k not in skip}


class Checkpointer:
    def __init__(self, directory: str, keep: int = 3, save_buffer: bool = True):
        self.directory = os.path.abspath(directory)
        self.save_buffer = save_buffer
        opts = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True,
                                            enable_async_checkpointing=False)
        self.mngr = ocp.CheckpointManager(self.directory, options=opts,
                                          item_names=("state", "meta"))

    def _strip(self, ts):
        if self.save_buffer:
            return ts
        return ts.replace(buffer=replay.ReplayState((), ts.buffer.pos, ts.buffer.size * 0))

    def save(self, step: int, ts, cfg_dict: dict, extra: dict | None = None) -> None:
        meta = {"step": int(step), "config": _meta_keys(cfg_dict), "has_buffer": self.save_buffer,
                **(extra or {})}
        self.mngr.save(int(step), args=ocp.args.Composite(
            state=ocp.args.StandardSave(self._strip(ts)), meta=ocp.args.JsonSave(meta)), force=True)
        self.mngr.wait_until_finished()

    def steps(self):
        return sorted(self.mngr.all_steps())

    def restore_latest(self, template, cfg_dict: dict, log=print):
        """Newest checkpoint that restores and matches the config: (step, state, meta) or None."""
        want = json.loads(json.dumps(_meta_keys(cfg_dict)))
        for step in reversed(self.steps()):
            try:
                meta = self.mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
                if meta.get("config") != want:
                    diff = sorted(k for k in set(want) | set(meta.get("config", {}))
                                  if want.get(k) != meta.get("config", {}).get(k))
                    raise ValueError(f"written with another config (differs in: {', '.join(diff)})")
                has_buf = meta.get("has_buffer", True)
                tmpl = template if has_buf else template.replace(
                    buffer=replay.ReplayState((), template.buffer.pos, template.buffer.size))
                abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, tmpl)
                st = self.mngr.restore(step, args=ocp.args.Composite(
                    state=ocp.args.StandardRestore(abstract)))["state"]
                if not has_buf:
                    st = st.replace(buffer=template.buffer)
                return step, st, meta
            except Exception as e:  # noqa: BLE001 - any failure means: fall back
                msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                log(f"checkpoint {step} in {self.directory} is unusable ({msg[:200]}); trying the previous one",
                    file=sys.stderr)
        return None

    def close(self):
        self.mngr.close()
