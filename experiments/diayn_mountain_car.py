"""DIAYN on MountainCarContinuous (reward without log p(z), as the original): `python -m experiments.diayn_mountain_car [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="mountain_car", algo="diayn", description="DIAYN on MountainCarContinuous (reward without log p(z), as the original)"))
