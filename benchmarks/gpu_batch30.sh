#!/usr/bin/env bash
# GPU batch 30 (≈ 9 min, one call; needs .whl at /tmp/site and .whlq at /tmp/siteq):
# 1. the peers at QDax's 5 skills with `--peer-flags own`: brax's SAC and QDax each in its own process
#    under the XLA_FLAGS the call started with (what their users get), ours under the flags `import
#    jaxskills` sets, as a `fast` GPU run trains (session 9 measured all three under ours: 1.15-1.23x).
# 2. issue 7's 10M-step run at 8192 envs (batch 29: 50,994 env steps/s at 8192 envs vs 46,605 at 256,
#    50 skills, H100): does the +9 % carry to a real run? (T13 sets its limit.)
. "$(dirname "$0")/gpu_lib.sh"
t 230 python3 -m benchmarks.peers --sac-pass separate --backend spring --num-envs 256 --batch-size 256 --utd 0.25 \
  --hidden 256,256 --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --interleave \
  --static-ready --peer-flags own --json "$OUT/peers30_own_flags.json"
T13=${T13:-330} bash "$(dirname "$0")/gpu_batch13.sh" --num-envs 8192 "$@"
