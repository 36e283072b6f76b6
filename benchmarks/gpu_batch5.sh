#!/usr/bin/env bash
# GPU batch 5 (≈ 6 min; the most needed first, as the call may be cut): after peeling the metrics
# off the update scan and drawing an iteration's SAC inputs and noise at once: ours vs brax SAC vs
# QDax side by side, kernels per update, a num_envs sweep, the update loop unrolled ×4, 8 seeds.
# At most 8 files under $OUT (the device tool's limit). Needs .whl, and .whlq at /tmp/siteq.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 200 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 300000 --peer-epochs 3 --json "$OUT/peers5.json"
t 40 python3 -m benchmarks.hlo_kernels --num-envs 256 --utd 0.25 --num-skills 5 --top 2 --json "$OUT/hlo5.json"
t 40 python3 -m benchmarks.adam_layouts --json "$OUT/adam_layouts.json"
t 150 python3 -m benchmarks.sweep --axis num_envs --values 2048,8192,16 --num-skills 50 --chunks 2 --out "$OUT/sweep_envs"
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25"
t 50 python3 -m benchmarks.steps_per_sec $P --num-envs 256 --num-skills 5 --unroll 4 --json "$OUT/sps_unroll4.json"
t 100 python3 -m benchmarks.steps_per_sec $P --num-envs 256 --num-skills 50 --num-seeds 8 --json "$OUT/sps_seeds8.json"
