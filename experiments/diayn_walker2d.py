"""DIAYN on Brax walker2d: `python -m experiments.diayn_walker2d [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="walker2d", algo="diayn", description="DIAYN skills on walker2d (seed paper §IV)"))
