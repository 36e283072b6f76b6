"""What every command-line entry point does first, `setup()`, and the parser they share, `Parser`.

1. XLA's GPU defaults (`jaxskills.xla.set_defaults`; JAXSKILLS_XLA_DEFAULTS=0 leaves XLA_FLAGS alone).
2. Known third-party start-up noise filtered, nothing else:
   - brax's "not actively being maintained" UserWarning (printed on every env built from MJCF);
   - MuJoCo's "compiler attribute 'settotalmass' is deprecated" warning (brax's half_cheetah.xml
     uses it); MuJoCo's other warnings still go to stderr as before;
   - "Failed to import warp" / "Failed to import mujoco_warp", which `mujoco.mjx` prints when the
     optional NVIDIA Warp backend is not installed (jaxskills does not use it).
   The MuJoCo ones are filtered when mujoco is first imported (an import hook, so commands that
   never touch brax import nothing more).
Library code does not call this: importing jaxskills changes no environment variable, warning
filter or import hook.
"""
from __future__ import annotations

import argparse
import contextlib
import importlib.machinery
import io
import os
import sys
import warnings

from jaxskills import xla

class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, `error: ... (see --help)` with exit code 2
    (argparse would print the whole usage block before it). refuse(arg): the one-line refusal of
    a command-line argument (a retired flag), or None to let argparse read it."""

    def __init__(self, *args, refuse=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.refuse = refuse

    def error(self, message):
        self.exit(2, f"error: {message} (see --help)\n")

    def parse_known_args(self, args=None, namespace=None):
        for a in (sys.argv[1:] if args is None else args) if self.refuse else ():
            if self.refuse(a):
                self.error(self.refuse(a))
        return super().parse_known_args(args, namespace)


BRAX_UNMAINTAINED = "Brax System, piplines and environments are not actively being maintained"
MUJOCO_QUIET = ("compiler attribute 'settotalmass' is deprecated",)
PRINTED_QUIET = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _mujoco_warning(msg):
    if not any(q in msg for q in MUJOCO_QUIET):
        sys.stderr.write(f"WARNING: {msg}\n\n")  # as MuJoCo prints it without a callback


def _quiet_mujoco(mujoco):
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)


def _run_quietly(exec_module, module):
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            exec_module(module)
    finally:
        kept = [ln for ln in buf.getvalue().splitlines(True) if not ln.startswith(PRINTED_QUIET)]
        sys.stdout.write("".join(kept))


class _QuietImports:
    """Meta-path finder: wraps the import of `mujoco` (to set its warning callback) and of
    `mujoco.mjx.warp` (to drop its two prints); any other module is left to the other finders."""

    def find_spec(self, name, path=None, target=None):
        if name not in ("mujoco", "mujoco.mjx.warp"):
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def quiet_exec(module):
            if name == "mujoco":
                exec_module(module)
                _quiet_mujoco(module)
            else:
                _run_quietly(exec_module, module)

        spec.loader.exec_module = quiet_exec
        return spec


def quiet_third_party():
    """Filter the known third-party start-up noise (module docstring)."""
    warnings.filterwarnings("ignore", message=BRAX_UNMAINTAINED, category=UserWarning)
    if "mujoco" in sys.modules:
        _quiet_mujoco(sys.modules["mujoco"])
    if not any(isinstance(f, _QuietImports) for f in sys.meta_path):
        sys.meta_path.insert(0, _QuietImports())


def setup(environ=os.environ):
    """Call first thing in a command-line entry point (before JAX's first computation)."""
    xla.set_defaults(environ)
    quiet_third_party()
