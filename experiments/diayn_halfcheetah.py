"""DIAYN on Brax halfcheetah: `python -m experiments.diayn_halfcheetah [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="halfcheetah", algo="diayn", description="DIAYN skills on halfcheetah (seed paper §IV)"))
