#!/usr/bin/env bash
# GPU batch 7 (≈ 8 min): XLA command-buffer settings at the peer config (one process each, as
# XLA_FLAGS is read at start-up), then the current commit's kernels per update (with the optimised
# HLO, to list them) and with and without one parameter vector per network (--flat-params), and fused vs unfused at 16 envs. At most 8 files under $OUT.
# Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25 --num-envs 256 --num-skills 5"
run() { local name=$1 flags=$2; shift 2; echo "### $name: XLA_FLAGS=$flags $*"
  XLA_FLAGS="$flags" timeout 70 python3 -m benchmarks.steps_per_sec $P "$@" --json "/tmp/sps_$name.json" 2>&1 | f; }
run default ""
run flat_params "" --flat-params
run concurrent_regions "--xla_gpu_command_buffer_scheduling_mode=CONCURRENT_REGIONS"
run concurrent "--xla_gpu_command_buffer_scheduling_mode=CONCURRENT"
run while_unroll "--xla_gpu_enable_command_buffer=+WHILE --xla_gpu_command_buffer_unroll_loops=true"
run no_triton_gemm "--xla_gpu_enable_triton_gemm=false"
S="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 400 --chunks 2 --utd 0.0625 --num-envs 16 --num-skills 5 --unfused"
small() { local name=$1 flags=$2; echo "### small $name: XLA_FLAGS=$flags (16 envs, 1 update per iteration, fused vs unfused)"
  XLA_FLAGS="$flags" timeout 80 python3 -m benchmarks.steps_per_sec $S --json "/tmp/sps_small_$name.json" 2>&1 | f; }
small default ""
small while_unroll "--xla_gpu_enable_command_buffer=+WHILE --xla_gpu_command_buffer_unroll_loops=true"
python3 - "$OUT/sps_flags.json" <<'PY'
import glob, json, sys
rows = {p.split("sps_")[1][:-5]: json.load(open(p)) for p in sorted(glob.glob("/tmp/sps_*.json"))}
json.dump(rows, open(sys.argv[1], "w"), indent=1)
for k, v in rows.items():
    print(k, {kk: v.get(kk) for kk in ("env_steps_per_sec", "updates_per_sec", "compile_s", "fusion_ratio")})
PY
t 60 python3 -m benchmarks.hlo_kernels --num-envs 256 --utd 0.25 --num-skills 5 --top 2 --json "$OUT/hlo7.json" --dump /tmp/hlo7.txt
t 60 python3 -m benchmarks.hlo_kernels --num-envs 256 --utd 0.25 --num-skills 5 --top 2 --flat-params --json "$OUT/hlo7_flat.json" --dump /tmp/hlo7_flat.txt
tar czf "$OUT/hlo7.tgz" -C /tmp hlo7.txt hlo7_flat.txt
