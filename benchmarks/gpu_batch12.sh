#!/usr/bin/env bash
# GPU batch 12 (≈ 8.5 min; after batch 11): fused vs unfused at 16 envs and at the paper's MountainCar
# setting (1 update per iteration), 8 seeds at the paper's HalfCheetah setting (1 env, UTD 1, batch
# 128, 300×300), the skills sweep at the peer config, the num_envs sweep 1 → 8192 at 50 skills
# (8192: the block presampling of session 3), all with the session-3 defaults. Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
# fused vs unfused at the paper's DIAYN MountainCar setting (1 env, 1 update per step, batch 128, 300×300)
t 80 python3 -m benchmarks.steps_per_sec --env mountain_car --num-envs 1 --batch-size 128 --hidden 300,300 \
  --utd 1 --num-skills 50 --iters-per-chunk 2000 --chunks 2 --unfused --json "$OUT/sps12_unfused_mc.json"
# 8 seeds vmapped vs one at the paper's HalfCheetah setting (1 env, 1 update per env step)
t 90 python3 -m benchmarks.steps_per_sec --env halfcheetah --backend spring --num-envs 1 --batch-size 128 --hidden 300,300 \
  --utd 1 --num-skills 50 --iters-per-chunk 1000 --chunks 2 --num-seeds 8 --json "$OUT/sps12_seeds8_paper.json"
t 60 python3 -m benchmarks.steps_per_sec --env halfcheetah --backend spring --batch-size 256 --hidden 256,256 \
  --iters-per-chunk 400 --chunks 2 --utd 0.0625 --num-envs 16 --num-skills 5 --unfused --json "$OUT/sps12_unfused16.json"
t 120 python3 -m benchmarks.sweep --axis num_skills --values 5,50,100 --num-envs 256 --chunks 2 --out "$OUT/sweep12_skills"
t 180 python3 -m benchmarks.sweep --axis num_envs --values 1,16,256,2048,8192 --num-skills 50 --steps-per-chunk 4096 --chunks 3 --out "$OUT/sweep12_envs"
