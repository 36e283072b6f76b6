#!/usr/bin/env bash
# GPU batch 29 (≈ 9 min, one call): issue 7's scaling sweeps as a `--preset fast` GPU run trains
# (`benchmarks.sweep --fast`: overlap, interleave where it can run, no readiness cond where >= 1 update
# per iteration): 1 → 8192 envs at 50 skills (two sweeps: the small counts with shorter chunks), then
# 5 → 100 skills at 256 envs. Needs .whl at /tmp/site. Plots and JSON under $OUT.
# Session 10: the limits below cut the 2048- and 8192-env and 100-skill points (compiles of 54-121 s);
# they ran in a second call: `sweep --fast --axis num_envs --values 8192,2048 ... --out sweep29_envs_big`
# (280 s) and `--axis num_skills --values 100 ... --out sweep29_skills100` (150 s), then --merge.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 150 python3 -m benchmarks.sweep --fast --axis num_envs --values 1,16 --num-skills 50 --steps-per-chunk 4096 \
  --out "$OUT/sweep29_envs_small"
t 200 python3 -m benchmarks.sweep --fast --axis num_envs --values 256,2048,8192 --num-skills 50 --steps-per-chunk 65536 \
  --out "$OUT/sweep29_envs"
t 200 python3 -m benchmarks.sweep --fast --axis num_skills --values 5,50,100 --num-envs 256 --steps-per-chunk 25600 \
  --out "$OUT/sweep29_skills"
python3 -m benchmarks.sweep --axis num_envs --merge "$OUT/sweep29_envs_small.json,$OUT/sweep29_envs.json" --out "$OUT/sweep29_envs_all"
