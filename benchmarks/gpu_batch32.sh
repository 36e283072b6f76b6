#!/usr/bin/env bash
# GPU batch 32 (≈ 9 min, one call; needs .whl at /tmp/site and .whlq at /tmp/siteq): what matters most
# of batches 30 and 31 when a session has one call's device time.
# 1. the peers at QDax's 5 skills with `--peer-flags own` (batch 30 item 1).
# 2. the bias-in-dot A/B at 5 and 50 skills in one process each (batch 31 items 2-3).
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name --format=csv,noheader
t 230 python3 -m benchmarks.peers --sac-pass separate --backend spring --num-envs 256 --batch-size 256 --utd 0.25 \
  --hidden 256,256 --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --interleave \
  --static-ready --peer-flags own --json "$OUT/peers32_own_flags.json"
V=sep_flat_overlap_static_inter,sep_flat_overlap_static_inter_bias
t 160 python3 -m benchmarks.steps_per_sec $PEER --num-skills 5 --variants $V,$V --json "$OUT/sps32_bias5.json"
t 130 python3 -m benchmarks.steps_per_sec $PEER --num-skills 50 --variants $V --json "$OUT/sps32_bias50.json"
