"""DIAYN in EDL's bottleneck maze (Campos et al. critique): `python -m experiments.diayn_maze [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="maze_square_bottleneck", algo="diayn", description="DIAYN in EDL's bottleneck maze (Campos et al. critique)"))
