#!/usr/bin/env bash
# GPU batch 14 (≈ 7 min; first thing next session): under CONCURRENT command buffers brax's SAC
# (41.2k) and QDax (43.3k) overtook our one pass (35.5k; batch 11), and 50 skills cost 22 % against
# 5 (batch 12). A/B in one process each: SAC's losses one by one + the discriminator's own step
# (sep, sep_flat: what the peers do, independent branches for XLA to overlap) vs the one pass
# (join_flat = the default; flat = its own discriminator step, at 50 skills), at 5 and at 50 skills; the update's kernels at 5 and 50 skills;
# the 8192-env point (block presampling). All with the update loop unrolled ×2 (the GPU default).
# Then `gpu_batch15.sh` (peers again, and the 10M-step run) with whichever layout wins as the default.
# Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25 --num-envs 256"
t 140 python3 -m benchmarks.steps_per_sec $P --num-skills 5 --variants join_flat,sep,sep_flat --json "$OUT/sps14_variants5.json"
t 130 python3 -m benchmarks.steps_per_sec $P --num-skills 50 --variants join_flat,flat,sep_flat --json "$OUT/sps14_variants50.json"
for k in 5 50; do  # the update's GPU kernels at 5 and 50 skills (50 skills cost 22 %, batch 12)
  t 60 python3 -m benchmarks.hlo_kernels --num-envs 256 --utd 0.25 --num-skills $k --top 1 --flat-params --json "$OUT/hlo14_$k.json" --dump /tmp/hlo14_$k.txt
  gzip -c /tmp/hlo14_$k.txt > "$OUT/hlo14_$k.txt.gz"
done
t 80 python3 -m benchmarks.sweep --axis num_envs --values 8192 --num-skills 50 --steps-per-chunk 8192 --chunks 3 --out "$OUT/sweep14_8192"
