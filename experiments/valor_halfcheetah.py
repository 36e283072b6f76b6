"""VALOR on Brax halfcheetah: `python -m experiments.valor_halfcheetah [--preset paper|fast|demo] [flags]`."""
import sys

from experiments.common import main

if __name__ == "__main__":
    sys.exit(main(env="halfcheetah", algo="valor", description="VALOR (uniform contexts with the K curriculum, bidirectional-LSTM trajectory decoder) on halfcheetah"))
