#!/usr/bin/env bash
# GPU batch 3 (one 10-minute call, ≈ 9 min): the one-pass SAC update against the previous commit
# (unpacked in .old/ by `git archive 8e598ae | tar -x -C .old`) and against the peers, same card.
# Needs .whl (brax, mujoco) on PYTHONPATH and, for QDax, .whlq unpacked at /tmp/siteq.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="--env halfcheetah --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --num-skills 5 --hidden 256,256 --iters-per-chunk 100 --chunks 3"
t 330 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 300000 --peer-epochs 3 --json "$OUT/peers3.json"
t 75 python3 -m benchmarks.steps_per_sec $P --sac-pass separate --json "$OUT/sps_separate.json"
(cd .old && PYTHONPATH=/tmp/site:$PWD t 75 python3 -m benchmarks.steps_per_sec $P --json "$OUT/sps_old.json")
t 75 python3 -m benchmarks.steps_per_sec $P --json "$OUT/sps_one.json"
