"""DIAYN on Brax inverted_pendulum: `python -m experiments.diayn_inverted_pendulum [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="inverted_pendulum", algo="diayn", description="DIAYN skills on inverted_pendulum (seed paper §IV)"))
