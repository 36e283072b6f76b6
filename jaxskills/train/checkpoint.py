"""Atomic orbax checkpoints of the whole `TrainState` (networks, optimisers, replay buffer,
env and option states, PRNG keys, counters, curriculum), keeping the last K.

Orbax writes each step into `<step>.orbax-checkpoint-tmp-*` and renames it when complete, so a
crash mid-save leaves the previous checkpoint as the newest one (`all_steps` ignores tmp dirs;
we delete them when a run is continued). After the rename we add `jaxskills_files.json`, the
size and CRC32 of every file, so that a later truncation or corruption of any file is caught
before orbax reads it. A checkpoint that fails to restore (bad file, other config, other code)
is reported in one line and the previous one is tried; when an older one is used, the newer
unusable ones are moved to `<run>/checkpoints_unusable/` (kept for inspection, never
overwritten by the continued run).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import shutil
import sys
import time
import zlib

import jax
import orbax.checkpoint as ocp

from jaxskills.train.config import Config
from jaxskills.train.migrate import migrate_config


MANIFEST = "jaxskills_files.json"
TMP_MARK = ".orbax-checkpoint-tmp"


def _meta_keys(cfg_dict):
    # fields that may change on resume without changing the trajectory of training
    skip = {"total_steps", "eval_episodes"}
    return {k: v for k, v in cfg_dict.items() if k not in skip}


def _added_defaults(saved: dict, want: dict) -> dict:
    """The Config defaults of the fields that `want` has and `saved` lacks: fields added to the
    code after the checkpoint was written, whose default is the behaviour the run trained with
    (a new switch is off by default), so a run from older code resumes under it."""
    defaults = {f.name: f.default for f in dataclasses.fields(Config)
                if f.default is not dataclasses.MISSING}
    missing = [k for k in want if k not in saved and k in defaults]
    return json.loads(json.dumps({k: defaults[k] for k in missing}))


def _crc(path, block=1 << 22):
    c = 0
    with open(path, "rb") as f:
        while b := f.read(block):
            c = zlib.crc32(b, c)
    return c


def _files(step_dir):
    out = {}
    for root, _, names in os.walk(step_dir):
        for n in names:
            p = os.path.join(root, n)
            rel = os.path.relpath(p, step_dir)
            if rel != MANIFEST:
                out[rel] = p
    return out


def write_manifest(step_dir: str) -> None:
    files = {rel: [os.path.getsize(p), _crc(p)] for rel, p in sorted(_files(step_dir).items())}
    tmp = os.path.join(step_dir, MANIFEST + ".tmp")
    with open(tmp, "w") as f:
        json.dump(files, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, os.path.join(step_dir, MANIFEST))


def verify_manifest(step_dir: str) -> None:
    """Raise ValueError naming the first missing, truncated or changed file. No manifest (a kill
    between orbax's rename and our write): nothing to check, orbax's own errors still apply."""
    path = os.path.join(step_dir, MANIFEST)
    if not os.path.exists(path):
        return
    with open(path) as f:
        want = json.load(f)
    for rel, (size, crc) in want.items():
        p = os.path.join(step_dir, rel)
        if not os.path.exists(p):
            raise ValueError(f"file {rel} is missing")
        got = os.path.getsize(p)
        if got != size:
            raise ValueError(f"file {rel} is {got} bytes, {size} were written (truncated?)")
        if _crc(p) != crc:
            raise ValueError(f"file {rel} has changed since it was written (CRC mismatch)")


def _drop_empty(tree):
    """Zero-size arrays as None: orbax refuses to save them (MJX's Data has several, e.g. `act` of a
    model without actuator activations: MuJoCo Playground's envs)."""
    return jax.tree.map(lambda x: None if getattr(x, "size", 1) == 0 else x, tree)


def _fill_empty(template, restored):
    """The restored tree with `_drop_empty`'s None leaves back as the template's zero-size arrays."""
    return jax.tree.map(lambda t, r: t if r is None else r, template, restored, is_leaf=lambda x: x is None)


READ_ONLY_WARNING = "Given directory is read only"


@contextlib.contextmanager
def _without_absl_warning(prefix: str):
    """Drop absl log records that start with `prefix` while the block runs (other records pass)."""
    class Drop(logging.Filter):
        def filter(self, record):
            return not str(record.msg).startswith(prefix)

    log, f = logging.getLogger("absl"), Drop()
    log.addFilter(f)
    try:
        yield
    finally:
        log.removeFilter(f)


def _err_line(e: Exception) -> str:
    s = str(e).strip()
    return (s.splitlines()[0] if s else type(e).__name__)[:200]


class Checkpointer:
    """A run's checkpoints/: save, and restore the newest usable one. read_only: for reading
    another run (the report, finetuning from skills): nothing there is removed, moved or made."""

    def __init__(self, directory: str, keep: int = 3, save_buffer: bool = True, log=None,
                 read_only: bool = False):
        self.directory = os.path.abspath(directory)
        self.save_buffer, self.read_only = save_buffer, read_only
        self.log = log or (lambda m: print(m, file=sys.stderr, flush=True))
        if not read_only:
            self._remove_partial()
        # read-only: the options orbax would set itself, with a warning each (keep nothing, save never)
        self.opts = ocp.CheckpointManagerOptions(max_to_keep=None if read_only else keep, create=not read_only,
                                                 enable_async_checkpointing=False, read_only=read_only,
                                                 **({"save_interval_steps": 0} if read_only else {}))
        self.mngr = self._manager()

    def _manager(self):
        with _without_absl_warning(READ_ONLY_WARNING):  # orbax says so on every read-only open
            return ocp.CheckpointManager(self.directory, options=self.opts, item_names=("state", "meta"))

    def _remove_partial(self):
        if not os.path.isdir(self.directory):
            return
        for name in sorted(os.listdir(self.directory)):
            if TMP_MARK in name:
                shutil.rmtree(os.path.join(self.directory, name), ignore_errors=True)
                self.log(f"removed {name}: a checkpoint whose save was interrupted")

    def _strip(self, ts):
        if not self.save_buffer:
            ts = ts.replace(buffer=ts.buffer.replace(data=(), size=ts.buffer.size * 0))
        return _drop_empty(ts)

    def step_dir(self, step: int) -> str:
        return os.path.join(self.directory, str(int(step)))

    def save(self, step: int, ts, cfg_dict: dict, extra: dict | None = None) -> None:
        assert not self.read_only, "a read-only Checkpointer saves nothing"
        meta = {"step": int(step), "config": _meta_keys(cfg_dict), "has_buffer": self.save_buffer,
                **(extra or {})}
        self.mngr.save(int(step), args=ocp.args.Composite(
            state=ocp.args.StandardSave(self._strip(ts)), meta=ocp.args.JsonSave(meta)), force=True)
        self.mngr.wait_until_finished()
        write_manifest(self.step_dir(step))

    def steps(self):
        return sorted(self.mngr.all_steps())

    def _restore(self, step, template, want):
        verify_manifest(self.step_dir(step))
        meta = self.mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
        got = migrate_config(meta.get("config", {}))[0]  # retired fields as today's
        if want is None:  # each checkpoint against its own config
            want = got
        got = {**_added_defaults(got, want), **got}
        if got != want:
            diff = sorted(k for k in set(want) | set(got) if want.get(k) != got.get(k))
            raise ValueError(f"written with another config (differs in: {', '.join(diff)})")
        has_buf = meta.get("has_buffer", True)
        tmpl = template if has_buf else template.replace(
            buffer=template.buffer.replace(data=()))
        abstract = jax.tree.map(_target, _drop_empty(tmpl))
        st = self.mngr.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(abstract)))["state"]
        st = _fill_empty(tmpl, st)
        if not has_buf:
            st = st.replace(buffer=template.buffer)
        return st, meta

    def restore_latest(self, template, cfg_dict: dict | None):
        """Newest checkpoint that verifies, restores and matches the config (cfg_dict None: the
        config it was saved with, e.g. a run read by code that has added config fields since):
        (step, state, meta), or None (then nothing was moved). Newer unusable ones are moved
        aside, unless read_only."""
        want = None if cfg_dict is None else json.loads(json.dumps(_meta_keys(cfg_dict)))
        bad = []
        for step in reversed(self.steps()):
            try:
                st, meta = self._restore(step, template, want)
            except Exception as e:  # noqa: BLE001 - any failure means: fall back
                self.log(f"checkpoint {self.step_dir(step)} is unusable: {_err_line(e)}")
                bad.append(step)
                continue
            if bad:
                if not self.read_only:
                    self._move_aside(bad)
                self.log(f"using the previous good checkpoint, step {step:,}")
            return step, st, meta
        return None

    def _move_aside(self, steps):
        dest = self.directory + "_unusable"
        os.makedirs(dest, exist_ok=True)
        for s in steps:
            target = os.path.join(dest, f"{s}" if not os.path.exists(os.path.join(dest, str(s)))
                                  else f"{s}-{time.strftime('%Y%m%d-%H%M%S')}")
            os.replace(self.step_dir(s), target)
            self.log(f"moved unusable checkpoint {s} to {target}")
        self.mngr.close()
        self.mngr = self._manager()

    def close(self):
        self.mngr.close()


def _target(x):
    """The restore target of one leaf: its own placement where it has one (a resumed run's live
    state), else this process's first device. A shape-only template (reports, transfer, the
    study's export) must name a device: without one orbax places the arrays where they were saved
    and refuses a checkpoint written on other devices (a GPU run read on a CPU: "Topology
    mismatch")."""
    s = ocp.utils.to_shape_dtype_struct(x)
    if getattr(s, "sharding", None) is not None:
        return s
    return jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=jax.sharding.SingleDeviceSharding(jax.devices()[0]))


def restore_read_only(ck_dir: str, template, cfg_dict: dict | None = None, log=None):
    """(step, state, metadata) of the newest checkpoint in `ck_dir` that restores against
    `template`, or None; nothing in the folder is moved or written (reports, transfer)."""
    ck = Checkpointer(ck_dir, log=log, read_only=True)
    try:
        return ck.restore_latest(template, cfg_dict)
    finally:
        ck.close()
