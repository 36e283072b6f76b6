"""jaxskills: intrinsically motivated option discovery (DIAYN, VIC, VALOR) in JAX.

Importing the package changes nothing in the environment: the command-line entry points call
`jaxskills.cli_setup()` first (XLA's GPU defaults, `jaxskills.xla`; quiet third-party start-up,
`jaxskills.cli`)."""
from jaxskills.cli import setup as cli_setup

__version__ = "0.1.0"

# The Python API (README, "Python API"), imported on first use: `import jaxskills` stays light.
# (`train` is `jaxskills.train.loop.train`: the name `jaxskills.train` is the subpackage.)
_API = {"make_config": "jaxskills.train.config", "load_skills": "jaxskills.skills", "Skills": "jaxskills.skills"}


def __getattr__(name):
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'jaxskills' has no attribute {name!r}")
