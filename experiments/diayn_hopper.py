"""DIAYN on Brax hopper: `python -m experiments.diayn_hopper [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="hopper", algo="diayn", description="DIAYN skills on hopper (seed paper §IV)"))
