"""XLA's GPU defaults and the quiet start: set by the command-line entry points, not on import."""
import importlib.util
import os
import subprocess
import sys

import pytest

from jaxskills import xla

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
USER = "--xla_cpu_multi_thread_eigen=false"


def _py(code, **env):
    e = {k: v for k, v in os.environ.items() if not k.startswith("JAXSKILLS_")}
    e.update({"PYTHONPATH": ROOT, "XLA_FLAGS": USER, **env})
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip().splitlines()


def test_importing_jaxskills_leaves_xla_flags_and_warning_filters_alone():
    out = _py("import os, sys, warnings\n"
              "import jaxskills, jaxskills.train.trainer, jaxskills.analysis\n"
              "from jaxskills import cli\n"
              "print(os.environ['XLA_FLAGS'])\n"
              "print(any(isinstance(f, cli._QuietImports) for f in sys.meta_path) or "
              "any(f[1] is not None and 'Brax' in f[1].pattern for f in warnings.filters))\n"
              "print('JAXSKILLS_USER_XLA_FLAGS' in os.environ)")
    assert out == [USER, "False", "False"]


def test_cli_setup_adds_the_gpu_defaults_keeps_the_users_and_can_be_opted_out():
    out = _py("import os, jaxskills; jaxskills.cli_setup(); print(os.environ['XLA_FLAGS'])")
    assert out == [" ".join((USER, *xla.GPU_DEFAULTS))]
    own = "--xla_gpu_command_buffer_scheduling_mode=LHS --xla_gpu_enable_command_buffer="
    assert _py("import os, jaxskills; jaxskills.cli_setup(); print(os.environ['XLA_FLAGS'])", XLA_FLAGS=own) == [own]
    assert _py("import os, jaxskills; jaxskills.cli_setup(); print(os.environ['XLA_FLAGS'])",
               JAXSKILLS_XLA_DEFAULTS="0") == [USER]


def test_with_defaults_matches_flag_names_exactly():
    assert xla.with_defaults("--xla_gpu_enable_command_buffer_x=1").split()[1:] == list(xla.GPU_DEFAULTS)
    env = {"JAXSKILLS_XLA_DEFAULTS": "0"}
    xla.set_defaults(env)
    assert "XLA_FLAGS" not in env


def test_user_flags_survive_a_child_that_inherits_the_defaults():
    """user_flags (what --peer-flags own hands a peer) is the user's XLA_FLAGS also in a child of a
    process that set the defaults (it inherits them in XLA_FLAGS); a child given other flags keeps those."""
    parent = {"XLA_FLAGS": USER}
    assert xla.user_flags(parent) == USER
    xla.set_defaults(parent)
    child = dict(parent)
    assert child["XLA_FLAGS"] != USER and xla.user_flags(child) == USER
    xla.set_defaults(child)
    assert child["XLA_FLAGS"] == parent["XLA_FLAGS"] and xla.user_flags(dict(child)) == USER
    other = {**parent, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert xla.user_flags(other) == "--xla_force_host_platform_device_count=2"
    assert xla.user_flags({}) == ""


def test_cli_setup_filters_the_known_third_party_start_up_noise():
    """brax's "not maintained" warning, MuJoCo's settotalmass warning and mjx's "Failed to import
    warp" prints are gone after cli_setup; other MuJoCo warnings still reach stderr."""
    if importlib.util.find_spec("brax") is None:
        pytest.skip("brax not installed")
    code = ("import jaxskills; jaxskills.cli_setup()\n"
            "from jaxskills.envs import make_env; make_env('halfcheetah', backend='spring')\n"
            "import mujoco\n"
            "from jaxskills import cli; print(mujoco.get_mju_user_warning() is cli._mujoco_warning)\n"
            "cli._mujoco_warning('another warning')")
    e = {k: v for k, v in os.environ.items() if not k.startswith("JAXSKILLS_")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**e, "PYTHONPATH": ROOT, "JAX_PLATFORMS": "cpu"}, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    both = r.stdout + r.stderr
    for noise in ("not actively being maintained", "settotalmass", "Failed to import warp"):
        assert noise not in both, both
    assert r.stdout.strip() == "True" and "WARNING: another warning" in r.stderr
