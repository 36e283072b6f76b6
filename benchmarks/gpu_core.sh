#!/usr/bin/env bash
# One batch of GPU measurements for docs/PERFORMANCE.md (run through the device tool; logs under $OUT).
# Each step has its own time limit so that one slow compile can't eat the whole call.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv | tee "$OUT/gpu.txt"
# backends: raw stepping, random actions (issue 2: the default backend)
t 170 python3 -m benchmarks.env_backends --env halfcheetah --backends spring,generalized,mjx --num-envs 1024,4096 --steps 200
# the peer config (REFERENCES §5): spring, 256 envs, batch 256, UTD 0.25, 256x256; ours vs brax SAC
t 200 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 --num-skills 5 --json "$OUT/peers_spring_256.json"
# 50 skills
t 130 python3 -m benchmarks.steps_per_sec --env halfcheetah --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --num-skills 50 --hidden 256,256 --iters-per-chunk 200 --json "$OUT/sps_spring_256.json"
# 8 seeds vmapped vs one
t 150 python3 -m benchmarks.steps_per_sec --env halfcheetah --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --num-skills 50 --hidden 256,256 --iters-per-chunk 100 --num-seeds 8 --json "$OUT/sps_seeds8.json"
