#!/usr/bin/env bash
# GPU batch 10 (≈ 7 min; after gpu_batch9.sh): the session-3 defaults (discriminator in the critic
# ensemble, flat parameters, CONCURRENT command buffers) on the targets batch 8 could not reach:
# 8 seeds vmapped, fused vs unfused at 16 envs (1 update per iteration), the skills sweep at the
# peer config and the small end of the num_envs sweep. Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25"
t 120 python3 -m benchmarks.steps_per_sec $P --num-envs 256 --num-skills 50 --num-seeds 8 --json "$OUT/sps10_seeds8.json"
t 90 python3 -m benchmarks.steps_per_sec --env halfcheetah --backend spring --batch-size 256 --hidden 256,256 \
  --iters-per-chunk 400 --chunks 2 --utd 0.0625 --num-envs 16 --num-skills 5 --unfused --json "$OUT/sps10_unfused16.json"
t 170 python3 -m benchmarks.sweep --axis num_skills --values 5,25,50,100 --num-envs 256 --chunks 2 --out "$OUT/sweep10_skills"
t 100 python3 -m benchmarks.sweep --axis num_envs --values 1,16,256 --num-skills 50 --chunks 2 --out "$OUT/sweep10_envs"
