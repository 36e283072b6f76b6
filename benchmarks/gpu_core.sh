#!/usr/bin/env bash
# Batch of GPU measurements for docs/PERFORMANCE.md (run via the device tool; logs under $OUT).
set -x
OUT=${OUT:-/tmp/out}; mkdir -p $OUT
nvidia-smi --query-gpu=name,memory.total --format=csv | tee $OUT/gpu.txt
python3 -m benchmarks.env_backends --env halfcheetah --backends spring,generalized,mjx --num-envs 1024,4096 --steps 100 2>&1 | grep -v -i warn | tee $OUT/backends.txt
for be in generalized spring; do
python3 -m benchmarks.steps_per_sec --env halfcheetah --backend $be --num-envs 256 --batch-size 256 --utd 0.25 --num-skills 50 --hidden 256,256 --iters-per-chunk 200 --unfused --json $OUT/sps_${be}_256.json 2>&1 | grep -v -i warn | tail -3
done
python3 -m benchmarks.steps_per_sec --env halfcheetah --backend generalized --num-envs 2048 --batch-size 512 --utd 0.03125 --num-skills 50 --hidden 256,256 --iters-per-chunk 100 --json $OUT/sps_gen_2048.json 2>&1 | grep -v -i warn | tail -2
