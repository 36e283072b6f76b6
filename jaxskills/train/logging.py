"""metrics.jsonl, TensorBoard event files and a terminal progress line (steps/s, ETA).

metrics.jsonl is the record of a run: one JSON object per logging interval, `env_steps` first.
`tb/` mirrors its numeric columns (except the wall clock `time`) as TensorBoard scalars and is
rebuilt from metrics.jsonl on resume, so neither holds rows from after the checkpoint used.
"""
from __future__ import annotations

import glob
import json
import math
import os
import shutil
import struct
import sys
import time

from jaxskills.train.rundir import parse_metrics

TIMING_KEYS = ("steps_per_sec", "updates_per_sec", "time")  # differ run to run; all else must not


def _clean(v):
    if isinstance(v, (bool, str)) or v is None:
        return v
    if isinstance(v, int):
        return v
    if isinstance(v, (list, tuple)):  # per-seed columns (--num-seeds)
        return [_clean(x) for x in v]
    v = float(v)
    return None if math.isnan(v) or math.isinf(v) else v


class MetricsLogger:
    """Appends one JSON object per logging interval; mirrors scalars to TensorBoard.

    resume_step: None for a new run; else keep only rows with env_steps <= resume_step (a torn
    last line from a kill is dropped too) and rebuild tb/ from them. A line that is not a row
    anywhere else raises MetricsFileError before anything is rewritten (`parse_metrics`).
    `notes`: what was dropped, for the caller to print."""

    def __init__(self, run_dir: str, resume_step: int | None = None, tensorboard: bool = True):
        self.path = os.path.join(run_dir, "metrics.jsonl")
        self.tb_dir = os.path.join(run_dir, "tb")
        self.notes = []
        kept = self._truncate(resume_step) if resume_step is not None else []
        self.tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            shutil.rmtree(self.tb_dir, ignore_errors=True)
            self.tb = SummaryWriter(self.tb_dir, flush_secs=5)
            for row in kept:
                self._tb_row(row)
            self.tb.flush()

    def _truncate(self, env_steps: int):
        rows, torn, _ = parse_metrics(self.path)
        keep = [r for r in rows if r["env_steps"] <= env_steps]
        if torn:
            self.notes.append(f"{self.path} line {torn}: a row cut short by a kill; dropped")
        if len(keep) < len(rows):
            self.notes.append(f"{self.path}: dropped {len(rows) - len(keep)} row(s) after env step "
                              f"{env_steps:,}, the checkpoint resumed from (training repeats them)")
        tmp = self.path + ".tmp"
        with open(tmp, "w") as f:
            f.writelines(json.dumps(r) + "\n" for r in keep)
        os.replace(tmp, self.path)
        return keep

    def _tb_row(self, row):
        step = int(row["env_steps"])
        for k, v in row.items():
            if k not in ("env_steps", "time") and isinstance(v, (int, float)) and not isinstance(v, bool):
                self.tb.add_scalar(k, v, step)

    def log(self, row: dict) -> None:
        row = {k: _clean(v) for k, v in row.items()}
        with open(self.path, "a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
        if self.tb is not None:
            self._tb_row(row)
            self.tb.flush()

    def close(self):
        if self.tb is not None:
            self.tb.close()
            self.tb = None


def read_tensorboard(tb_dir: str) -> dict:
    """{tag: [(step, value), ...]} from every event file in tb_dir (TFRecord framing, CRCs
    checked), without TensorFlow or tensorboard."""
    from tensorboardX.crc32c import crc32c
    from tensorboardX.proto.event_pb2 import Event

    def masked(data):
        c = crc32c(data)
        return (((c >> 15) | (c << 17)) + 0xA282EAD8) & 0xFFFFFFFF

    out = {}
    for path in sorted(glob.glob(os.path.join(tb_dir, "events.out.tfevents.*"))):
        with open(path, "rb") as f:
            buf = f.read()
        i = 0
        while i < len(buf):
            header = buf[i:i + 8]
            (n,) = struct.unpack("<Q", header) if len(header) == 8 else (len(buf),)
            if i + 16 + n > len(buf):
                raise ValueError(f"{path}: truncated record at byte {i}")
            (hcrc,) = struct.unpack("<I", buf[i + 8:i + 12])
            data = buf[i + 12:i + 12 + n]
            (dcrc,) = struct.unpack("<I", buf[i + 12 + n:i + 16 + n])
            if masked(header) != hcrc or masked(data) != dcrc:
                raise ValueError(f"{path}: bad record CRC at byte {i}")
            i += 16 + n
            ev = Event.FromString(data)
            for v in ev.summary.value:
                out.setdefault(v.tag, []).append((ev.step, v.simple_value))
    return out


class Progress:
    """One updating terminal line: steps, steps/s, ETA and a few metrics. Silent if quiet."""

    def __init__(self, total: int, quiet: bool = False,
                 keys=("disc_acc", "disc_loss", "q_loss", "ep_return")):
        self.total, self.quiet, self.keys = total, quiet, keys
        self.t0 = time.time()
        self.start_steps = None
        self.tty = sys.stderr.isatty()

    def update(self, steps: int, metrics: dict) -> None:
        if self.quiet:
            return
        if self.start_steps is None:
            self.start_steps, self.t0 = steps, time.time()
            return self._print(steps, None, metrics)
        dt = time.time() - self.t0
        self._print(steps, (steps - self.start_steps) / max(dt, 1e-9), metrics)

    def _print(self, steps, sps, metrics):
        frac = min(steps / max(self.total, 1), 1.0)
        bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
        eta = "?" if not sps else _fmt_time((self.total - steps) / sps)
        ms = " ".join(f"{k}={metrics[k]:.3g}" for k in self.keys
                      if isinstance(metrics.get(k), (int, float)) and math.isfinite(metrics[k]))
        line = (f"[{bar}] {steps:,}/{self.total:,} steps  "
                f"{'' if sps is None else f'{sps:,.0f} steps/s  '}ETA {eta}  {ms}")
        end = "\r" if self.tty and steps < self.total else "\n"
        print(line.ljust(100), end=end, file=sys.stderr, flush=True)

    def exclude(self, seconds: float) -> None:
        """Leave `seconds` (e.g. a compile mid-run) out of the steps/s and the ETA."""
        self.t0 += seconds

    def message(self, text: str) -> None:
        if not self.quiet:
            if self.tty:
                print(file=sys.stderr)
            print(text, file=sys.stderr, flush=True)


def _fmt_time(s: float) -> str:
    s = int(max(s, 0))
    return f"{s // 3600}h{(s % 3600) // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"
