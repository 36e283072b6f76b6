# Shared by the GPU batch scripts (sourced): $OUT for the files that come back, `f` filters
# the noise out of a log, `t LIMIT CMD...` runs CMD under a time limit with a "### CMD" header.
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
f() { grep -v -i -E "warn|warp|settotalmass|^ *$" ; }
t() { local s=$1; shift; echo "### $*"; timeout "$s" "$@" 2>&1 | f; }
# the peer config's steps_per_sec flags (REFERENCES §5), without the skill count
PEER="--env halfcheetah --backend spring --batch-size 256 --hidden 256,256 --iters-per-chunk 100 --chunks 3 --utd 0.25 --num-envs 256"
