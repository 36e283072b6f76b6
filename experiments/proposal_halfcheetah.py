"""The seed paper's proposal on Brax halfcheetah: `python -m experiments.proposal_halfcheetah [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="halfcheetah", algo="proposal", description="the seed paper's proposal (DIAYN's per-state q(Ω|s) with a learned prior and chained options) on halfcheetah"))
