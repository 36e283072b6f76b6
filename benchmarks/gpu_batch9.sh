#!/usr/bin/env bash
# GPU batch 9 (≈ 4.5 min; its first run, with a 200 s limit on the peers step, was cut before it wrote anything): the defaults after batch 8 (one pass,
# discriminator in the critic ensemble, flat parameters on the GPU, XLA's CONCURRENT command-buffer
# scheduling set by `import jaxskills`) vs brax SAC and QDax DIAYN in the same process / environment,
# so the peers run under the same XLA flags. Needs .whl at /tmp/site and .whlq at /tmp/siteq.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 280 python3 -m benchmarks.peers --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --json "$OUT/peers9.json"
python3 -c "import json; d = json.load(open('$OUT/peers9.json')); print('XLA_FLAGS seen by ours:', d.get('xla_flags'))"
