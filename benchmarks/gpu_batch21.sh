#!/usr/bin/env bash
# GPU batch 21 (≈ 4 min): after batch 20 (--overlap +6 % at 50 skills under XLA's own scheduling):
# the updates on a second CUDA stream (jax's compute_on, `gpu_stream:1`) against overlap alone, one
# process; then overlap with WHILE/CONDITIONAL command buffers (both loops as graph nodes that
# CONCURRENT may run side by side), update loop not unrolled. Cond-less programs throughout.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25 --num-envs 256 --num-skills ${K21:-50}"
t 130 python3 -m benchmarks.steps_per_sec $P --variants sep_flat_overlap_static,sep_flat_overlap_stream_static "$@" --json "$OUT/sps21_stream.json"
t 100 env XLA_FLAGS="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL" python3 -m benchmarks.steps_per_sec $P --unroll 1 \
  --variants sep_flat_overlap_static "$@" --json "$OUT/sps21_while.json"
