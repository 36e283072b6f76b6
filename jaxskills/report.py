"""`python -m jaxskills.report RUN_DIR`: what the skills of a trained run do.

The command's name; its code (`make_report`, `load_run`, the options and their defaults) is
`jaxskills.analysis.report`.
"""
import sys

from jaxskills.analysis.report import main

if __name__ == "__main__":
    sys.exit(main())
