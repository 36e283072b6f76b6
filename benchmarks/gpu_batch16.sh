#!/usr/bin/env bash
# GPU batch 16 (≈ 6 min): where the 50-skill cost lives (batch 12: 5 skills 35.1k, 50 skills 27.3k
# env steps/s at the peer config): `profile_updates` splits an iteration into the env step +
# bookkeeping, one DIAYN update and one SAC-only update, at 5 and at 50 skills (SAC-only at 50 skills
# still sees the 50-wide one-hot in its input: if it too grows, the cost is the skill input, not the
# discriminator). Then WHILE/CONDITIONAL command buffers under CONCURRENT with the update loop not
# unrolled (batch 11 failed only with unrolled loops), against the default, one process each.
# Extra flags go to ours. Needs .whl at /tmp/site.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
for k in 5 50; do
  t 110 python3 -m benchmarks.profile_updates --env halfcheetah --backend spring --num-envs 256 --utd 0.25 \
    --batch-size 256 --hidden 256,256 --num-skills $k --episode-length 1000 --iters-per-chunk 50 "$@"
done
P="$PEER --num-skills 5"
t 70 python3 -m benchmarks.steps_per_sec $P --unroll 1 "$@" --json "$OUT/sps16_unroll1.json"
t 70 env XLA_FLAGS="--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL" python3 -m benchmarks.steps_per_sec $P --unroll 1 "$@" --json "$OUT/sps16_while.json"
