#!/usr/bin/env bash
# GPU batch 15 (≈ 5 min; after batch 14 and its default change, if any): ours with the defaults vs
# brax SAC and QDax DIAYN in one process (all under the CONCURRENT flag `import jaxskills` sets).
# Extra flags go to ours (e.g. `bash gpu_batch15.sh --sac-pass separate`). Then `gpu_batch13.sh` (the 10M-step run, ≈ 6 min) in its own call. Needs .whl at /tmp/site, .whlq at /tmp/siteq.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 280 python3 -m benchmarks.peers "$@" --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --json "$OUT/peers15.json"
