#!/usr/bin/env bash
# Env steps/s of the single-GPU training program at the peer config, this tree against an older
# checkout of the trainer, alternating twice so that drift shows:
#
#   git worktree add /tmp/before adcdb9e   # the trainer before the fill-up scan and --schedule
#   BEFORE=/tmp/before bash benchmarks/before_after.sh
#
# The old tree's equivalent of the `fast` preset's program past min_replay is its variant
# sep_flat_overlap_static_inter (no readiness cond, overlap, substeps inside the update loop);
# this tree's is sep_flat_inter. Each line: which tree, then steps_per_sec's output.
set -u
H="--env halfcheetah --backend spring --num-envs 256 --utd 0.25 --batch-size 256 --hidden 256,256 --num-skills 5 --chunks 3"
for round in 1 2; do
  if [ -n "${BEFORE:-}" ]; then
    echo "before (round $round):"
    (cd "$BEFORE" && PYTHONPATH="$BEFORE" python3 -m benchmarks.steps_per_sec $H --variants sep_flat_overlap_static_inter | head -1)
  fi
  echo "after (round $round):"
  PYTHONPATH="$PWD" python3 -m benchmarks.steps_per_sec $H --variants sep_flat_inter | head -1
done
