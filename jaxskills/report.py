"""`python -m jaxskills.report RUN_DIR`: what the skills of a trained run do.

The command's home is `jaxskills.analysis.report` (`make_report`, `load_run`, the options and
their defaults); this module keeps the command name and the old import path working.
"""
import sys

from jaxskills.analysis.report import DEFAULTS, load_run, main, make_report, read_metrics  # noqa: F401

if __name__ == "__main__":
    sys.exit(main())
