#!/usr/bin/env bash
# GPU batch 33 (≈ 8 min, one call; needs .whl at /tmp/site): the forward bias add by XLA flags
# instead of by the model (`--bias-in-dot`, batch 32). Batch 14's GPU program ran every forward
# layer as a Triton gemm fusion followed by its own bias-add kernel (4 of ≈ 27 kernels an update on
# the critical path). XLA rewrites dot + bias (+ ReLU) into one cuBLASLt call with a BIAS / BIAS_RELU
# epilogue under --xla_gpu_enable_cublaslt=true (off by default), but a dot that the Triton gemm pass
# took first stays a Triton fusion: so once with cuBLASLt allowed, once with Triton gemms off too.
# One process per flag set (XLA_FLAGS are per process; `import jaxskills` adds its defaults to each),
# the program a `fast` GPU run trains (interleaved, cond-less), 5 skills, the peer config; then the
# critical path under the flags that ran fastest is for the next session to read from hlo33_*.json.
# Prediction: if the epilogues fuse, −4 kernels an update on the path, ≈ +10–15 % updates/s (as
# --bias-in-dot if XLA fuses its concatenation); cuBLAS on 256-row gemms may be slower than Triton's.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name --format=csv,noheader
V=sep_flat_overlap_static_inter
LT="--xla_gpu_enable_cublaslt=true"
NT="--xla_gpu_enable_cublaslt=true --xla_gpu_enable_triton_gemm=false"
t 140 python3 -m benchmarks.steps_per_sec $PEER --num-skills 5 --variants $V --json "$OUT/sps33_base.json"
XLA_FLAGS="$LT" t 140 python3 -m benchmarks.steps_per_sec $PEER --num-skills 5 --variants $V --json "$OUT/sps33_lt.json"
XLA_FLAGS="$NT" t 140 python3 -m benchmarks.steps_per_sec $PEER --num-skills 5 --variants $V --json "$OUT/sps33_lt_notriton.json"
H="--env halfcheetah --backend spring --num-envs 256 --utd 0.25 --batch-size 256 --hidden 256,256 --num-skills 5 --static-ready --interleave --path --top 1"
XLA_FLAGS="$NT" t 100 python3 -m benchmarks.hlo_kernels $H --json "$OUT/hlo33_lt_notriton.json" --dump /tmp/hlo33.txt
gzip -c /tmp/hlo33.txt > "$OUT/hlo33_lt_notriton.txt.gz"
