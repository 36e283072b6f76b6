"""VIC in EDL's bottleneck maze: `python -m experiments.vic_maze [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="maze_square_bottleneck", algo="vic", description="VIC in EDL's bottleneck maze"))
