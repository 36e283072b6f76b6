"""DIAYN on Brax ant: `python -m experiments.diayn_ant [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="ant", algo="diayn", description="DIAYN skills on ant (seed paper §IV)"))
