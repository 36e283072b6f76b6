#!/usr/bin/env bash
# GPU batch 22 (≈ 9 min, one call), after session 7 (--overlap +5–6 % side by side; +WHILE command
# buffers ≈ +3–7 %, one process each). 50 skills, 256 envs, cond-less programs, halfcheetah `spring`:
# 1. default flags, one process: --overlap; + --interleave (spring's 16 physics substeps inside the
#    update loop, one beside every 3 updates: independent kernels in one CUDA graph, which CONCURRENT
#    may run side by side; prediction ≈ +15–25 %). (The resets by select, `*_select`, wait for a later
#    batch: ≈ +1 % predicted, and this call is full.)
# 2. +WHILE,+CONDITIONAL with the update loop unrolled ×2 (the trainer's GPU default; never run so).
# 3. issue 7's 10M-step run (`gpu_batch13.sh`; `fast` has --overlap) with --interleave if it won in 1,
#    under +WHILE if 2 ran faster than 1's --overlap (NO_RUN=1 skips it). Extra flags go to steps_per_sec.
# Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
W="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL"
P="$PEER --num-skills 50"
t 150 python3 -m benchmarks.steps_per_sec $P --variants sep_flat_overlap_static,sep_flat_overlap_static_inter "$@" --json "$OUT/sps22_default.json"
t 75 env XLA_FLAGS="$W" python3 -m benchmarks.steps_per_sec $P --unroll 2 --variants sep_flat_overlap_static "$@" --json "$OUT/sps22_while2.json"
[ -n "$NO_RUN" ] && exit 0  # NO_RUN=1: the A/Bs only (≈ 4 min), for a call with little device time left
read -r FLAG XF <<<"$(python3 - "$OUT/sps22_default.json" "$OUT/sps22_while2.json" <<'PY'
import json, sys
def sps(path, k):
    try:
        return json.load(open(path))["variants"][k].get("env_steps_per_sec", 0)
    except Exception:
        return 0
base = sps(sys.argv[1], "sep_flat_overlap_static")
flag = "--interleave" if sps(sys.argv[1], "sep_flat_overlap_static_inter") > base else "-"
print(flag, "while" if sps(sys.argv[2], "sep_flat_overlap_static") > base else "-")
PY
)"
[ "$FLAG" = "-" ] && FLAG=""
echo "### 10M-step run: flags '$FLAG', XLA: ${XF}"
if [ "$XF" = "while" ]; then XLA_FLAGS="$W" T13=${T13:-300} bash "$(dirname "$0")/gpu_batch13.sh" $FLAG
else T13=${T13:-300} bash "$(dirname "$0")/gpu_batch13.sh" $FLAG; fi
