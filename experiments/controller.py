"""Train a skill controller: a meta-policy that picks one of a skill run's frozen skills every k
steps to maximise the env's reward (jaxskills.objectives.controller).

    python -m experiments.controller --from runs/diayn_halfcheetah_... --switch-every 100
    python -m experiments.controller --resume RUN_DIR

eval.json gains controller_return (greedy meta-policy), random_skills_return (a uniformly random
skill every k steps) and best_skill_return (the best single skill held for the whole episode).
"""
import sys

from experiments.skills_cli import main

if __name__ == "__main__":
    sys.exit(main(kind="controller", description=__doc__))
