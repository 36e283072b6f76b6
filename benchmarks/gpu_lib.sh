# Shared by the GPU batch scripts (sourced): $OUT for the files that come back, `f` filters
# the noise out of a log, `t LIMIT CMD...` runs CMD under a time limit with a "### CMD" header.
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"
f() { grep -v -i -E "warn|warp|settotalmass|^ *$" ; }
t() { local s=$1; shift; echo "### $*"; timeout "$s" "$@" 2>&1 | f; }
