#!/usr/bin/env bash
# Second GPU batch: peers after the flat replay buffer, the VIC/VALOR/proposal presets from the
# command line (issue 3), CUDA graphs around loop bodies. Logs under $OUT. Needs ~9 minutes of one call.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 300 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 --num-skills 5 --peer-steps 400000 --peer-epochs 3 --json "$OUT/peers2_spring_256.json"
for a in vic valor proposal; do
  t 65 python3 -m experiments.run --algo $a --env halfcheetah --preset fast --total-steps 204800 --quiet --run-dir "$OUT/runs/$a"
  tail -1 "$OUT/runs/$a/metrics.jsonl" 2>/dev/null | cut -c1-700
  rm -rf "$OUT/runs/$a/checkpoints" "$OUT/runs/$a/tb"
done
echo "### XLA command buffers incl. WHILE/CONDITIONAL (CUDA graphs around the loop bodies)"
XLA_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL" \
  t 60 python3 -m benchmarks.steps_per_sec --env halfcheetah --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --num-skills 5 --hidden 256,256 --iters-per-chunk 100 --chunks 2 --json "$OUT/sps_cmdbuf.json"
