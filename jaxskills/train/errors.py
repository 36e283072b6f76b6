"""What a run raises to its command line, each with its exit code (docs/RUNS.md)."""
from __future__ import annotations

import signal


class ConfigError(ValueError):
    """Bad flags or run dir: one line per problem (the CLI prints them, exit code 2)."""


class RunError(RuntimeError):
    """The run cannot go on: no usable checkpoint (exit code 3)."""


class NonFiniteError(RunError):
    """A loss or parameter became NaN/Inf (exit code 3); the newest checkpoint is the last good one."""


class StartupInterrupted(KeyboardInterrupt):
    """SIGINT/SIGTERM before training started (start-up, compilation): nothing to checkpoint."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


class Interrupted(Exception):
    """SIGINT/SIGTERM: a checkpoint was written (if any interval ran) and the run stopped."""

    def __init__(self, signum: int, step: int, run_dir: str):
        self.signum, self.step, self.run_dir = signum, step, run_dir
        self.where = (f"stopped by {signal.Signals(signum).name} at env step {step:,} "
                      f"({'checkpoint written' if step else 'nothing to checkpoint yet'})")
        super().__init__(f"{self.where}; continue with --resume {run_dir}")
