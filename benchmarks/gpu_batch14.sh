#!/usr/bin/env bash
# GPU batch 14 (≈ 8 min; first thing next session): under CONCURRENT command buffers brax's SAC
# (41.2k) and QDax (43.3k) overtook our one pass (35.5k; batch 11). A/B, in one process, the update
# layouts: SAC's losses one by one + the discriminator's own step (sep, sep_flat; what the peers do,
# giving XLA independent branches to overlap) vs the one pass (join_flat, own), with the update loop
# unrolled ×2 (the new GPU default); then the peers again, in one process with ours, under the same flags.
# Needs .whl at /tmp/site and .whlq at /tmp/siteq.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25 --num-envs 256 --num-skills 5"
t 200 python3 -m benchmarks.steps_per_sec $P --variants sep,sep_flat,join_flat,own --json "$OUT/sps14_variants.json"
t 280 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --json "$OUT/peers14.json"
