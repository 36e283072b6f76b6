"""metrics.jsonl, TensorBoard event files and a terminal progress line (steps/s, ETA)."""
from __future__ import annotations

import json
import math
import os
import sys
import time


def _clean(v):
    v = float(v)
    return None if math.isnan(v) or math.isinf(v) else v


class MetricsLogger:
    """Appends one JSON object per logging interval; mirrors scalars to TensorBoard."""

    def __init__(self, run_dir: str, tensorboard: bool = True):
        self.path = os.path.join(run_dir, "metrics.jsonl")
        self.tb = None
        if tensorboard:
            try:
                from tensorboardX import SummaryWriter

                self.tb = SummaryWriter(os.path.join(run_dir, "tb"), flush_secs=5)
            except ImportError:  # pragma: no cover
                self.tb = None

    def truncate_after(self, env_steps: int) -> None:
        """On resume: drop rows written after the checkpoint we resumed from."""
        if not os.path.exists(self.path):
            return
        with open(self.path) as f:
            rows = [l for l in f if l.strip()]
        keep = []
        for line in rows:
            try:
                if json.loads(line)["env_steps"] <= env_steps:
                    keep.append(line)
            except (ValueError, KeyError):
                break  # a torn last line from a kill
        tmp = self.path + ".tmp"
        with open(tmp, "w") as f:
            f.writelines(keep)
        os.replace(tmp, self.path)

    def log(self, row: dict) -> None:
        row = {k: (_clean(v) if not isinstance(v, (str, bool)) else v) for k, v in row.items()}
        with open(self.path, "a") as f:
            f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())
        if self.tb is not None:
            step = int(row["env_steps"])
            for k, v in row.items():
                if k != "env_steps" and isinstance(v, float):
                    self.tb.add_scalar(k, v, step)
            self.tb.flush()

    def close(self):
        if self.tb is not None:
            self.tb.close()


def read_metrics(run_dir: str):
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        return [json.loads(l) for l in f if l.strip()]


class Progress:
    """One updating terminal line: steps, steps/s, ETA and a few metrics. Silent if quiet."""

    def __init__(self, total: int, quiet: bool = False, keys=("disc_acc", "disc_loss", "ep_return")):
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
        sps = (steps - self.start_steps) / max(dt, 1e-9)
        self._print(steps, sps, metrics)

    def _print(self, steps, sps, metrics):
        frac = min(steps / max(self.total, 1), 1.0)
        bar = "#" * int(24 * frac) + "-" * (24 - int(24 * frac))
        eta = "?" if not sps else _fmt_time((self.total - steps) / sps)
        ms = " ".join(f"{k}={metrics[k]:.3g}" for k in self.keys if k in metrics and metrics[k] is not None)
        line = (f"[{bar}] {steps:,}/{self.total:,} steps  "
                f"{'' if sps is None else f'{sps:,.0f} steps/s  '}ETA {eta}  {ms}")
        end = "\r" if self.tty and steps < self.total else "\n"
        print(line.ljust(100), end=end, file=sys.stderr, flush=True)

    def message(self, text: str) -> None:
        if not self.quiet:
            if self.tty:
                print(file=sys.stderr)
            print(text, file=sys.stderr, flush=True)


def _fmt_time(s: float) -> str:
    s = int(max(s, 0))
    return f"{s // 3600}h{(s % 3600) // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"
