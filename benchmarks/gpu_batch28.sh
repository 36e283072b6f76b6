#!/usr/bin/env bash
# GPU batch 28 (≈ 9 min, one call), after session 9 (the `fast` preset now interleaves on a GPU):
# 0. the smoke check: VIC, VALOR and 2 DIAYN seeds under `--preset fast`, now interleaved (CPU-tested only)
# 1. the peers at 50 skills (session 9 measured them at QDax's 5), ours as a `fast` GPU run trains
# 2. 8 vmapped seeds at the peer config, 50 skills, interleaved (batch 12, env step first: 2.93×)
# Needs .whl at /tmp/site and .whlq at /tmp/siteq (docs/PERFORMANCE.md's install line).
. "$(dirname "$0")/gpu_lib.sh"
bash "$(dirname "$0")/gpu_smoke.sh"
t 200 python3 -m benchmarks.peers --sac-pass separate --backend spring --num-envs 256 --batch-size 256 --utd 0.25 \
  --hidden 256,256 --num-skills 50 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --interleave \
  --static-ready "$@" --json "$OUT/peers28_50skills.json"
t 150 python3 -m benchmarks.steps_per_sec $PEER --num-skills 50 --interleave --num-seeds 8 "$@" --json "$OUT/sps28_seeds.json"
