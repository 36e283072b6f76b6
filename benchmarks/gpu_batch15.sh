#!/usr/bin/env bash
# GPU batch 15 (≈ 3 min; ran in session 5 with --sac-pass separate, since then the default): ours with the defaults vs
# brax SAC and QDax DIAYN in one process (all under the CONCURRENT flag `import jaxskills` sets);
# the readiness cond's cost at the paper's MountainCar setting.
# Extra flags go to ours (e.g. `bash gpu_batch15.sh --sac-pass separate`). Then `gpu_batch13.sh` (the 10M-step run, ≈ 6 min) in its own call. Needs .whl at /tmp/site, .whlq at /tmp/siteq.
. "$(dirname "$0")/gpu_lib.sh"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
t 280 python3 -m benchmarks.peers "$@" --backend spring --num-envs 256 --batch-size 256 --utd 0.25 --hidden 256,256 \
  --num-skills 5 --peers brax_sac,qdax_diayn --peer-steps 200000 --peer-epochs 2 --json "$OUT/peers15.json"
# the per-iteration readiness cond (a host read of a predicate each iteration on a GPU) at the
# paper's MountainCar setting, where an iteration is ≈ 150 µs: with vs without, one process
t 90 python3 -m benchmarks.steps_per_sec --env mountain_car --num-envs 1 --batch-size 128 --hidden 300,300 \
  --utd 1 --num-skills 50 --iters-per-chunk 2000 --chunks 2 --variants join_flat,join_flat_static --json "$OUT/sps15_cond_mc.json"
