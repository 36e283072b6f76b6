#!/usr/bin/env bash
# GPU batch 13 (≈ 6 min): issue 7's 10M-step target as a user runs it: DIAYN on halfcheetah, 50
# skills, UTD 0.25, batch 256, 256 envs, the peers' 256×256 networks (the `fast` preset otherwise),
# `spring`, one checkpoint at the end. run_info.json's session says compile_seconds, train_seconds
# and checkpoint_seconds apart. Extra flags go to the run; T13 sets its time limit (560 s). XLA_FLAGS come from the environment. Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t "${T13:-560}" python3 -m experiments.diayn_halfcheetah --preset fast --backend spring --num-envs 256 --utd 0.25 \
  --batch-size 256 --num-skills 50 --hidden 256,256 --disc-hidden 256,256 --total-steps 10000000 \
  --buffer-size 1000000 --log-every 256000 --checkpoint-every 0 --eval-episodes 1 --run-dir /tmp/r10m --quiet "$@"
cp /tmp/r10m/run_info.json /tmp/r10m/metrics.jsonl /tmp/r10m/eval.json "$OUT/" 2>/dev/null
python3 - "$OUT/run_info.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))["sessions"][-1]
print({k: s.get(k) for k in ("status", "end_step", "compile_seconds", "train_seconds", "checkpoint_seconds", "devices")})
if s.get("train_seconds"):
    print(f"{s['end_step'] / s['train_seconds']:,.0f} env steps/s over the run; {s['train_seconds'] / 60:.2f} min of training")
PY
