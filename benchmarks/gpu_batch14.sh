#!/usr/bin/env bash
# GPU batch 14 (≈ 5 min; ran in session 5, docs/PERFORMANCE.md "Batches 14 and 15"): under CONCURRENT command buffers brax's SAC
# (41.2k) and QDax (43.3k) overtook our one pass (35.5k; batch 11), and 50 skills cost 22 % against
# 5 (batch 12). A/B in one process each: SAC's losses one by one + the discriminator's own step
# (sep_flat: what the peers do, independent branches for XLA to overlap) vs the one pass
# (join_flat = the default), at 5 and at 50 skills; the update's kernels at 5 and 50 skills; the
# 100-skill point of the skills sweep. All with the update loop unrolled ×2 (the GPU default).
# Then `gpu_batch15.sh` (peers again) with whichever layout wins as the default. Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="$PEER"
t 100 python3 -m benchmarks.steps_per_sec $P --num-skills 5 --variants join_flat,sep_flat --json "$OUT/sps14_variants5.json"
t 100 python3 -m benchmarks.steps_per_sec $P --num-skills 50 --variants join_flat,sep_flat --json "$OUT/sps14_variants50.json"
t 60 python3 -m benchmarks.steps_per_sec $P --num-skills 100 --json "$OUT/sps14_skills100.json"
for k in 5 50; do  # the update's GPU kernels at 5 and 50 skills (50 skills cost 22 %, batch 12)
  t 50 python3 -m benchmarks.hlo_kernels --num-envs 256 --utd 0.25 --num-skills $k --top 1 --flat-params --json "$OUT/hlo14_$k.json" --dump /tmp/hlo14_$k.txt
  gzip -c /tmp/hlo14_$k.txt > "$OUT/hlo14_$k.txt.gz"
done
