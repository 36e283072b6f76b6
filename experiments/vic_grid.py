"""VIC in the four-rooms grid world (Gregor et al.): `python -m experiments.vic_grid [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="grid_four_rooms", algo="vic", description="VIC in the four-rooms grid world (Gregor et al.)"))
