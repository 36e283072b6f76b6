"""Finetune the best skill of a skill run on the env's own reward.

    python -m experiments.finetune --from runs/diayn_halfcheetah_... --env halfcheetah [--total-steps N]
    python -m experiments.finetune --resume RUN_DIR

Every skill is rolled out deterministically on --env, the best by the env's return is fixed and SAC
continues from its policy and critics (jaxskills.train.transfer). With --baseline (default) SAC
from scratch with the same config, seed and budget runs in RUN_DIR/baseline, and
RUN_DIR/comparison.{json,png} compare the two.
"""
import sys

from experiments.skills_cli import main

if __name__ == "__main__":
    sys.exit(main(kind="finetune", description=__doc__))
