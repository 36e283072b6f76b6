#!/usr/bin/env bash
# GPU batch 17 (≈ 4 min): the env-count sweep at 50 skills with the new default (SAC's losses one by
# one; batch 14: 36.4k env steps/s at 256 envs against the one pass's 28.3k): does it reach issue 7's
# 42k (10M steps in 4 min) with more envs at UTD 0.25, batch 256? The 8192 point with block presampling;
# the readiness cond at MountainCar with the new default.
# Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 240 python3 -m benchmarks.sweep --axis num_envs --values 256,2048,4096,8192 --num-skills 50 \
  --steps-per-chunk 32768 --chunks 3 --out "$OUT/sweep17_envs50"
# the readiness cond with the new default at the paper's MountainCar setting (batch 15, one pass: +10.7 % without it)
t 90 python3 -m benchmarks.steps_per_sec --env mountain_car --num-envs 1 --batch-size 128 --hidden 300,300 \
  --utd 1 --num-skills 50 --iters-per-chunk 2000 --chunks 2 --variants sep_flat,sep_flat_static --json "$OUT/sps17_cond_mc.json"
