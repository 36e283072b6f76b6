#!/usr/bin/env bash
# GPU batch 25 (≈ 8.5 min, one call), after session 8 (`import jaxskills` now adds
# --xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL beside CONCURRENT: +14 % on an H200):
# 1. the peers at their config (5 skills) under the new default flags, in one process (brax's SAC in
#    it, QDax in a subprocess that inherits its XLA_FLAGS): does +WHILE help ours more than theirs?
# 2. --overlap vs --overlap --interleave under the new default (50 skills, cond-less programs): +4 %
#    under CONCURRENT alone (session 8); if it still wins, the `fast` preset takes it.
# Then, in its own call, the 10M-step run on this card: `T13=400 bash benchmarks/gpu_batch13.sh`.
# Needs .whl at /tmp/site and .whlq at /tmp/siteq (docs/PERFORMANCE.md's install line).
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 280 python3 -m benchmarks.peers --sac-pass separate --backend spring --num-envs 256 --batch-size 256 --utd 0.25 \
  --hidden 256,256 --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 "$@" --json "$OUT/peers25.json"
P="$PEER --num-skills 50"
t 150 python3 -m benchmarks.steps_per_sec $P --variants sep_flat_overlap_static,sep_flat_overlap_static_inter "$@" --json "$OUT/sps25_inter.json"
# 3. the update loop unrolled ×4 under the new default (×2 is the trainer's GPU default; with the
#    loops inside the CUDA graphs, a longer trip may no longer pay for itself)
t 75 python3 -m benchmarks.steps_per_sec $P --unroll 4 --variants sep_flat_overlap_static "$@" --json "$OUT/sps25_unroll4.json"
