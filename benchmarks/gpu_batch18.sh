#!/usr/bin/env bash
# GPU batch 18 (≈ 8 min, one call): batches 17 and 13 joined for a session with little device time.
# The 50-skill env sweep (SWEEP, default 256 and 2048 envs; the default: SAC's losses one by one), then issue 7's
# 10M-step run as a user runs it (`gpu_batch13.sh`) at the sweep's fastest env count.
# Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 150 python3 -m benchmarks.sweep --axis num_envs --values "${SWEEP:-256,2048}" --num-skills 50 \
  --steps-per-chunk 32768 --chunks 2 --out "$OUT/sweep18_envs50"
N=$(python3 - "$OUT/sweep18_envs50.json" <<'PY'
import json, sys
try:
    rows = [r for r in json.load(open(sys.argv[1])) if "error" not in r]
    print(max(rows, key=lambda r: r["env_steps_per_sec"])["swept"]["num_envs"])
except Exception:
    print(256)
PY
)
echo "### fastest env count: $N"
T13=${T13:-380} bash "$(dirname "$0")/gpu_batch13.sh" --num-envs "$N" "$@"
