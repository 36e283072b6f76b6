#!/usr/bin/env bash
# GPU smoke check (≈ 5 min): VIC, VALOR and 2 vmapped DIAYN seeds run a few intervals (train, eval,
# checkpoint) under the XLA flags `import jaxskills` sets and the `fast` preset (which interleaves on a GPU), side by side (no preallocation), and
# report their run_info status. For a new default flag's first run on other paths than DIAYN's.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name --format=csv,noheader
export XLA_PYTHON_CLIENT_PREALLOCATE=false
A="--preset fast --num-envs 64 --total-steps 20000 --log-every 10000 --checkpoint-every 0 --eval-episodes 1 --quiet --overwrite"
timeout 300 python3 -m experiments.vic_halfcheetah $A --run-dir /tmp/s_vic > "$OUT/smoke_vic.txt" 2>&1 &
timeout 300 python3 -m experiments.valor_halfcheetah $A --run-dir /tmp/s_valor > "$OUT/smoke_valor.txt" 2>&1 &
timeout 300 python3 -m experiments.diayn_halfcheetah $A --num-seeds 2 --run-dir /tmp/s_seeds > "$OUT/smoke_seeds.txt" 2>&1 &
wait
for r in vic valor seeds; do
  echo "### $r"; f < "$OUT/smoke_$r.txt" | tail -3
  python3 -c "import json,sys; s=json.load(open(sys.argv[1]))['sessions'][-1]; print({k: s.get(k) for k in ('status','end_step','schedule','compile_seconds','train_seconds')})" /tmp/s_$r/run_info.json 2>&1 | tail -1
done
