"""XLA settings for the GPU, set by the command-line entry points (not on import).

`set_defaults()` adds `GPU_DEFAULTS` to XLA_FLAGS, keeping any of these flags the user already
set, and does nothing with JAXSKILLS_XLA_DEFAULTS=0. XLA reads XLA_FLAGS when JAX starts its
backend (the first computation), so call it before that; `python -m experiments.*`,
`python -m jaxskills.report` and `python -m benchmarks.run` call it first thing (through
`jaxskills.cli.setup`). A library user who wants them calls it too. No effect on the CPU.

- CONCURRENT: XLA's CUDA graphs run independent kernels side by side (an update is a chain of small
  kernels with independent branches: +22.5 % on an H100, docs/PERFORMANCE.md).
- +WHILE,+CONDITIONAL: while loops (the update loop, physics substeps, the iteration scan) and conds
  are captured in the CUDA graphs too, so a loop trip launches no graph from the host (+14.2 % on an
  H200, docs/PERFORMANCE.md).
"""
from __future__ import annotations

import os

GPU_DEFAULTS = ("--xla_gpu_command_buffer_scheduling_mode=CONCURRENT",
                "--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL")


def with_defaults(flags: str) -> str:
    """`flags` with each of GPU_DEFAULTS appended unless a flag of that name is already there."""
    have = {tok.split("=")[0] for tok in flags.split()}
    for f in GPU_DEFAULTS:
        if f.split("=")[0] not in have:
            flags = f"{flags} {f}".strip()
    return flags


def user_flags(environ=os.environ) -> str:
    """XLA_FLAGS as the user set them, before `set_defaults` (what `benchmarks.peers --peer-flags
    own` hands a peer). A child process inherits the defaults its parent added, so `set_defaults`
    records the user's value in JAXSKILLS_USER_XLA_FLAGS; that record is trusted only while
    XLA_FLAGS is still what the defaults made of it (a child given other flags keeps those)."""
    flags = environ.get("XLA_FLAGS", "")
    recorded = environ.get("JAXSKILLS_USER_XLA_FLAGS")
    if recorded is not None and flags == with_defaults(recorded):
        return recorded
    return flags


def set_defaults(environ=os.environ) -> str | None:
    """Add GPU_DEFAULTS to environ's XLA_FLAGS (unless JAXSKILLS_XLA_DEFAULTS=0) and record the
    user's own value; returns XLA_FLAGS as it now is."""
    if environ.get("JAXSKILLS_XLA_DEFAULTS", "1") == "0":
        return environ.get("XLA_FLAGS")
    environ["JAXSKILLS_USER_XLA_FLAGS"] = user_flags(environ)
    environ["XLA_FLAGS"] = with_defaults(environ.get("XLA_FLAGS", ""))
    return environ["XLA_FLAGS"]
