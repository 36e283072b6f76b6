#!/usr/bin/env bash
# GPU batch 22 (≈ 9 min, one call): WHILE/CONDITIONAL command buffers (the update loop and spring's
# substep loop as CUDA-graph nodes, the env's reset cond as a conditional node). Session 7 saw, one
# process each on one H100, 50 skills, cond-less programs: default flags 35,998 (sep_flat_static) /
# 37,792 (--overlap); +WHILE with the update loop not unrolled 38,514 / 37,979 / 38,671 (overlap).
# XLA_FLAGS are per process, so: default flags with the env's resets by select (no reset cond: a GPU
# cond makes the host wait for its predicate) against the cond, in one process; +WHILE with the update
# loop unrolled ×2 (the trainer's GPU default; never run under WHILE); then issue 7's 10M-step run
# (`gpu_batch13.sh`; the `fast` preset has --overlap) under +WHILE if ×2 ran there, else under the
# default flags. Extra flags go to steps_per_sec. Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
W="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL"
P="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25 --num-envs 256 --num-skills 50"
t 110 python3 -m benchmarks.steps_per_sec $P --variants sep_flat_overlap_static,sep_flat_overlap_static_select "$@" --json "$OUT/sps22_default.json"
t 75 env XLA_FLAGS="$W" python3 -m benchmarks.steps_per_sec $P --unroll 2 --variants sep_flat_overlap_static "$@" --json "$OUT/sps22_while2.json"
OK=$(python3 - "$OUT/sps22_while2.json" <<'PY'
import json, sys
try:
    v = json.load(open(sys.argv[1]))["variants"]["sep_flat_overlap_static"]
    print("yes" if "error" not in v and v.get("finite") else "")
except Exception:
    print("")
PY
)
if [ -n "$OK" ]; then echo "### 10M-step run under $W"; XLA_FLAGS="$W" T13=${T13:-320} bash "$(dirname "$0")/gpu_batch13.sh"
else echo "### 10M-step run, default flags (+WHILE with unroll 2 did not run)"; T13=${T13:-320} bash "$(dirname "$0")/gpu_batch13.sh"; fi
