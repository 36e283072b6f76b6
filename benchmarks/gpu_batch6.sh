#!/usr/bin/env bash
# GPU batch 6 (≈ 3 min, for a nearly spent device budget): the current code vs brax's SAC side by
# side, then its kernels per update. Needs .whl on PYTHONPATH.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 150 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --peers brax_sac --peer-steps 200000 --peer-epochs 2 --json "$OUT/peers6.json"
t 40 python3 -m benchmarks.hlo_kernels --num-envs 256 --utd 0.25 --num-skills 5 --top 1 --json "$OUT/hlo6.json"
