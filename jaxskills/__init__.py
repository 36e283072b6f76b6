"""jaxskills: intrinsically motivated option discovery (DIAYN, VIC, VALOR) in JAX."""
import os as _os

__version__ = "0.1.0"

# XLA settings for the GPU, added to XLA_FLAGS unless that flag is already there or
# JAXSKILLS_XLA_DEFAULTS=0. They take effect only if jaxskills is imported before JAX starts its
# backend (the first computation). CONCURRENT: XLA's CUDA graphs run independent kernels side by
# side (our update is a chain of ~50 small kernels with independent branches: +23 % on an H100,
# docs/PERFORMANCE.md, batch 8). No effect on the CPU.
XLA_GPU_DEFAULTS = ("--xla_gpu_command_buffer_scheduling_mode=CONCURRENT",)


def _add_xla_defaults(environ=_os.environ):
    if environ.get("JAXSKILLS_XLA_DEFAULTS", "1") == "0":
        return
    flags = environ.get("XLA_FLAGS", "")
    for f in XLA_GPU_DEFAULTS:
        if f.split("=")[0] not in flags:
            flags = f"{flags} {f}".strip()
    environ["XLA_FLAGS"] = flags


_add_xla_defaults()
