"""Any algorithm on any env: `python -m experiments.run --algo vic --env hopper [flags]`.

--algo diayn | vic | valor | proposal (presets of --prior/--duration/--disc-input/--curriculum,
which can each be overridden), metra | lsd | dads (the methods after the seed paper, which take
none of the switches); every Config field is a flag, as in the other experiments."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(description="Option discovery: --algo diayn|vic|valor|proposal|metra|lsd|dads on --env (seed paper §II-V; "
                               "METRA, LSD, DADS)"))
