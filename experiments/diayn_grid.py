"""DIAYN in the four-rooms grid world: `python -m experiments.diayn_grid [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="grid_four_rooms", algo="diayn", description="DIAYN in the four-rooms grid world"))
