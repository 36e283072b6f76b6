#!/usr/bin/env bash
# GPU batch 8 (≈ 9.5 min; the most needed first, as the call may be cut). At the peer config
# (halfcheetah spring, 256 envs, batch 256, UTD 0.25, 256×256, 5 skills):
#   1. in one process: the discriminator's own step (own) vs joined to SAC's critic ensemble
#      (join) vs joined + one parameter vector per network (join_flat);
#   2. ours (join_flat) vs brax SAC vs QDax DIAYN side by side;
#   3. XLA's concurrent command-buffer scheduling (join_flat);
#   4. num_envs sweep points 2048, 8192 (50 skills); 5. kernels per update (join_flat).
# At most 8 files under $OUT. Needs .whl at /tmp/site and .whlq at /tmp/siteq.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="$PEER --num-skills 5"
t 150 python3 -m benchmarks.steps_per_sec $P --variants own,join,join_flat --json "$OUT/variants8.json"
t 210 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --flat-params --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --json "$OUT/peers8.json"
echo "### XLA_FLAGS=--xla_gpu_command_buffer_scheduling_mode=CONCURRENT (join_flat)"
XLA_FLAGS=--xla_gpu_command_buffer_scheduling_mode=CONCURRENT timeout 60 python3 -m benchmarks.steps_per_sec $P \
  --flat-params --json "$OUT/sps8_concurrent.json" 2>&1 | f
t 110 python3 -m benchmarks.sweep --axis num_envs --values 2048,8192 --num-skills 50 --chunks 2 --out "$OUT/sweep8_envs"
t 45 python3 -m benchmarks.hlo_kernels --num-envs 256 --utd 0.25 --num-skills 5 --top 1 --flat-params --json "$OUT/hlo8.json"
