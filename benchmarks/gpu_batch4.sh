#!/usr/bin/env bash
# GPU batch 4 (one 10-minute call, ≈ 8 min): kernels per update (the optimised HLO), XLA command buffers (CUDA graphs) around the loop
# bodies, 8 vmapped seeds, fused vs an unfused Python loop. Logs and JSON under $OUT.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 60 python3 -m benchmarks.hlo_kernels --num-envs 256 --utd 0.25 --num-skills 5 --dump "$OUT/hlo_diayn_gpu.txt" --json "$OUT/hlo_diayn.json"
t 60 python3 -m benchmarks.hlo_kernels --algo sac --num-envs 256 --utd 0.25 --num-skills 5 --json "$OUT/hlo_sac.json"
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3"
t 70 python3 -m benchmarks.steps_per_sec $P --num-envs 256 --utd 0.25 --num-skills 5 --json "$OUT/sps_default.json"
echo "### XLA_FLAGS command buffers + WHILE, CONDITIONAL"
XLA_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL" \
  t 70 python3 -m benchmarks.steps_per_sec $P --num-envs 256 --utd 0.25 --num-skills 5 --json "$OUT/sps_cmdbuf.json"
echo "### XLA_FLAGS command buffers off"
XLA_FLAGS="--xla_gpu_enable_command_buffer=" \
  t 70 python3 -m benchmarks.steps_per_sec $P --num-envs 256 --utd 0.25 --num-skills 5 --json "$OUT/sps_nocmdbuf.json"
t 120 python3 -m benchmarks.steps_per_sec $P --num-envs 256 --utd 0.25 --num-skills 50 --num-seeds 8 --json "$OUT/sps_seeds8.json"
t 70 python3 -m benchmarks.steps_per_sec $P --num-envs 16 --utd 0.0625 --num-skills 50 --unfused --json "$OUT/sps_unfused16.json"
t 70 python3 -m benchmarks.steps_per_sec $P --num-envs 256 --utd 0.25 --num-skills 50 --unfused --json "$OUT/sps_unfused256.json"
