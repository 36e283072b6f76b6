#!/usr/bin/env bash
# GPU batch 32 (≈ 9 min, one call; needs .whl at /tmp/site and .whlq at /tmp/siteq): what matters most
# of batches 30, 31 and 33 when a session has one call's device time.
# 1. the peers at QDax's 5 skills with `--peer-flags own` (batch 30 item 1).
# 2. the forward bias add by XLA's cuBLASLt epilogues, Triton gemms off (batch 33's likeliest flag set;
#    batch 14's path shows concatenations as kernels of their own, so batch 31's `--bias-in-dot` likely
#    gains ≈ 0): one process per flag set, the program a `fast` GPU run trains, 5 skills.
# `bash benchmarks/gpu_batch32.sh 1` runs step 1 only (≈ 4 min: a short call loses less when a machine is
# taken back mid-call, which returns nothing); `... 23` the rest; no argument: all.
. "$(dirname "$0")/gpu_lib.sh"
STEPS=${1:-123}
nvidia-smi --query-gpu=name --format=csv,noheader
[[ $STEPS == *1* ]] && t 230 python3 -m benchmarks.peers --sac-pass separate --backend spring --num-envs 256 --batch-size 256 --utd 0.25 \
  --hidden 256,256 --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --interleave \
  --static-ready --peer-flags own --json "$OUT/peers32_own_flags.json"
#    In the default-flags process also session 11's --split-matmuls (no concatenation on the actor's path).
V=sep_flat_overlap_static_inter
[[ $STEPS == *2* ]] && t 170 python3 -m benchmarks.steps_per_sec $PEER --num-skills 5 --variants $V,${V}_split --json "$OUT/sps32_base.json"
[[ $STEPS == *3* ]] && XLA_FLAGS="--xla_gpu_enable_cublaslt=true --xla_gpu_enable_triton_gemm=false" \
  t 130 python3 -m benchmarks.steps_per_sec $PEER --num-skills 5 --variants $V --json "$OUT/sps32_lt_notriton.json"
true
