#!/usr/bin/env bash
# GPU batch 20 (≈ 8 min, one call; ran in session 7 with a third, second-stream variant since removed):
# --overlap's A/B at the 10M target's config (halfcheetah `spring`, 256 envs, batch 256, UTD 0.25,
# 256×256, 50 skills), one process, the cond-less programs the run uses past min_replay (a GPU cond
# makes the host wait for the stream, so nothing overlaps across it); then issue 7's 10M-step run as a
# user runs it (`gpu_batch13.sh`, T13 default 330 s) with --overlap if it beat the default there.
# Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
P="$PEER --num-skills 50"
t 200 python3 -m benchmarks.steps_per_sec $P --variants sep_flat_static,sep_flat_overlap_static --json "$OUT/sps20_overlap.json"
FLAG=$(python3 - "$OUT/sps20_overlap.json" <<'PY'
import json, sys
try:
    v = json.load(open(sys.argv[1]))["variants"]
    sps = lambda k: v.get(k, {}).get("env_steps_per_sec", 0)
    print("--overlap" if sps("sep_flat_overlap_static") > sps("sep_flat_static") else "")
except Exception:
    print("")
PY
)
echo "### 10M-step run with: '${FLAG}'"
T13=${T13:-330} bash "$(dirname "$0")/gpu_batch13.sh" $FLAG "$@"
