"""VIC on Brax halfcheetah: `python -m experiments.vic_halfcheetah [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="halfcheetah", algo="vic", description="VIC (learned prior p^C(Ω|s0), chained fixed-length options, q(Ω|s0,s_f); seed paper Algorithm 1) on halfcheetah"))
