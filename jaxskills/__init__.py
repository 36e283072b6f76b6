"""jaxskills: intrinsically motivated option discovery (DIAYN, VIC, VALOR) in JAX.

Importing the package changes nothing in the environment: the command-line entry points call
`jaxskills.cli_setup()` first (XLA's GPU defaults, `jaxskills.xla`; quiet third-party start-up,
`jaxskills.cli`)."""
from jaxskills.cli import setup as cli_setup

__version__ = "0.1.0"
