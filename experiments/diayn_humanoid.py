"""DIAYN on Brax humanoid: `python -m experiments.diayn_humanoid [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="humanoid", algo="diayn", description="DIAYN skills on humanoid (seed paper §IV)"))
