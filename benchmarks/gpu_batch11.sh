#!/usr/bin/env bash
# GPU batch 11 (≈ 8.5 min; batch 9 plus the untried loop/scheduling settings and 8 seeds):
# (1) ours with the session-3 defaults vs brax SAC and QDax DIAYN in one process, so all three run
# under the CONCURRENT command-buffer scheduling that `import jaxskills` sets; (2) the update loop
# unrolled ×2 / ×4, CONCURRENT_REGIONS, +WHILE command buffers with unrolled loops (one process
# each: XLA_FLAGS is read at start-up); (3) 8 seeds vmapped vs 1. Needs .whl at /tmp/site, .whlq at /tmp/siteq.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 280 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --json "$OUT/peers11.json"
python3 -c "import json; d = json.load(open('$OUT/peers11.json')); print('XLA_FLAGS seen:', d.get('xla_flags'))"
P="$PEER --num-skills 5"
run() { local name=$1 flags=$2; shift 2; echo "### $name: XLA_FLAGS=$flags $*"
  XLA_FLAGS="$flags" timeout 60 python3 -m benchmarks.steps_per_sec $P "$@" --json "$OUT/sps11_$name.json" 2>&1 | f; }
C="--xla_gpu_command_buffer_scheduling_mode=CONCURRENT"
run unroll2 "$C" --unroll 2
run unroll4 "$C" --unroll 4
run regions "--xla_gpu_command_buffer_scheduling_mode=CONCURRENT_REGIONS"
run while "$C --xla_gpu_enable_command_buffer=+WHILE --xla_gpu_command_buffer_unroll_loops=true"
t 110 python3 -m benchmarks.steps_per_sec --env halfcheetah --backend spring --batch-size 256 --hidden 256,256 \
  --iters-per-chunk 100 --chunks 3 --utd 0.25 --num-envs 256 --num-skills 50 --num-seeds 8 --json "$OUT/sps11_seeds8.json"
