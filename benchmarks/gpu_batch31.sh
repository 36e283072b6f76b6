#!/usr/bin/env bash
# GPU batch 31 (≈ 10 min, one call; needs .whl at /tmp/site): the per-update critical path.
# Under CONCURRENT command buffers independent kernels run side by side, so an update is bound by its
# longest chain of dependent kernels. `benchmarks.hlo_kernels --path` lists that chain for the program
# a `fast` GPU run trains (interleaved, cond-less, 5 skills, peer config), then with each layer's bias
# inside its matmul (`--bias-in-dot`: batch 14's HLO had a separate bias-add kernel after every
# forward gemm on the path, ≈ 4 of ≈ 27 kernels an update). Then the A/B in one process (5 and 50
# skills), and §5 item 2 (2048 envs, interleaved or not) if time is left.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name --format=csv,noheader
H="--env halfcheetah --backend spring --num-envs 256 --utd 0.25 --batch-size 256 --hidden 256,256 --num-skills 5 --static-ready --interleave --path --top 1"
t 100 python3 -m benchmarks.hlo_kernels $H --json "$OUT/hlo31.json" --dump /tmp/hlo31.txt
t 100 python3 -m benchmarks.hlo_kernels $H --bias-in-dot --json "$OUT/hlo31_bias.json" --dump /tmp/hlo31_bias.txt
t 100 python3 -m benchmarks.hlo_kernels $H --split-matmuls --json "$OUT/hlo31_split.json"
gzip -c /tmp/hlo31.txt > "$OUT/hlo31.txt.gz"; gzip -c /tmp/hlo31_bias.txt > "$OUT/hlo31_bias.txt.gz"
# (+ session 11's --split-matmuls: the critic's [s, a] and the policy heads' gradient concatenations off the actor's path)
V=sep_flat_overlap_static_inter,sep_flat_overlap_static_inter_bias,sep_flat_overlap_static_inter_split
t 240 python3 -m benchmarks.steps_per_sec $PEER --num-skills 5 --variants $V,$V --json "$OUT/sps31_bias5.json"
t 150 python3 -m benchmarks.steps_per_sec $PEER --num-envs 2048 --num-skills 50 --iters-per-chunk 20 \
  --variants sep_flat_overlap_static,sep_flat_overlap_static_inter --json "$OUT/sps31_2048.json"
