"""jaxskills: intrinsically motivated option discovery (DIAYN, VIC, VALOR) in JAX."""
import os as _os

__version__ = "0.1.0"

# XLA settings for the GPU, added to XLA_FLAGS unless that flag is already there or
# JAXSKILLS_XLA_DEFAULTS=0. They take effect only if jaxskills is imported before JAX starts its
# backend (the first computation). No effect on the CPU.
# - CONCURRENT: XLA's CUDA graphs run independent kernels side by side (our update is a chain of
#   ~50 small kernels with independent branches: +23 % on an H100, docs/PERFORMANCE.md, batch 8).
# - +WHILE,+CONDITIONAL: the while loops (update loop, physics substeps, the iteration scan) and
#   conds are captured in the CUDA graphs too, so a loop trip launches no graph from the host:
#   +14 % on an H200 (43.8k vs 38.3k env steps/s at the peer config, 50 skills; ≈ +3–7 % on an
#   H100; docs/PERFORMANCE.md, session 8). A user's own --xla_gpu_enable_command_buffer wins.
XLA_GPU_DEFAULTS = ("--xla_gpu_command_buffer_scheduling_mode=CONCURRENT",
                    "--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL")


def _with_defaults(flags):
    have = {tok.split("=")[0] for tok in flags.split()}
    for f in XLA_GPU_DEFAULTS:
        if f.split("=")[0] not in have:
            flags = f"{flags} {f}".strip()
    return flags


def _add_xla_defaults(environ=_os.environ):
    if environ.get("JAXSKILLS_XLA_DEFAULTS", "1") == "0":
        return
    environ["XLA_FLAGS"] = _with_defaults(environ.get("XLA_FLAGS", ""))


def _user_xla_flags(environ=_os.environ):
    """XLA_FLAGS as the user set them, before the defaults above (benchmarks.peers --peer-flags
    own). A child process inherits the defaults its jaxskills parent added (pytest-xdist workers,
    subprocesses), so the user's value travels in JAXSKILLS_USER_XLA_FLAGS; it is trusted only
    while XLA_FLAGS is still what the defaults made of it (a child given other flags keeps those)."""
    flags = environ.get("XLA_FLAGS", "")
    inherited = environ.get("JAXSKILLS_USER_XLA_FLAGS")
    if inherited is not None and flags == _with_defaults(inherited):
        flags = inherited
    environ["JAXSKILLS_USER_XLA_FLAGS"] = flags
    return flags


USER_XLA_FLAGS = _user_xla_flags()
_add_xla_defaults()
