#!/usr/bin/env bash
# GPU batch 19 (≈ 5 min, one call): --overlap (the updates sample the buffer before this step's
# insert, so they do not wait for the env step) at the 10M target's config (halfcheetah `spring`,
# 256 envs, batch 256, UTD 0.25, 256×256, 50 skills), one process: the default (sep_flat), overlap
# under XLA's scheduling alone, overlap with the updates on a second CUDA stream (compute_on
# "gpu_stream:1"); then overlap with WHILE/CONDITIONAL command buffers (the update loop and the env
# step's substep loop as graph nodes that CONCURRENT may run side by side), update loop not unrolled.
# Extra flags go to steps_per_sec. Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25 --num-envs 256 --num-skills ${K19:-50}"
t 200 python3 -m benchmarks.steps_per_sec $P --variants sep_flat_static,sep_flat_overlap_static,sep_flat_overlap_stream_static "$@" --json "$OUT/sps19_overlap.json"
t 130 env XLA_FLAGS="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL" python3 -m benchmarks.steps_per_sec $P --unroll 1 \
  --variants sep_flat_overlap_static,sep_flat_static "$@" --json "$OUT/sps19_while.json"
