#!/usr/bin/env bash
# The runs behind docs/results/lookahead.md, in three lanes (each a private stack on its own
# namespace; the order they ran in): lanes 0 and 2 the look-ahead oracle; lane 1 the one-push
# oracle's exp4, the baseline and cnn with the new proposals and with the paper's one length,
# then random and the one-push oracle's other sets. Resumes: the same command again goes on.
#   bash scripts/issue34-runs.sh [OUT=runs/issue34] [LANES="0 1 2"]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/issue34}
LANES=${2:-0 1 2}
S=".venv/bin/python -m singulate.cli"
mkdir -p "$OUT"

run() { # lane name experiment seed ranker [lengths...]
  local lane=$1 name=$2 exp=$3 seed=$4 ranker=$5
  shift 5
  echo "lane $lane: $name" >&2
  $S bench --experiment "$exp" --ranker "$ranker" ${@:+--lengths "$@"} --seed "$seed" --no-recording \
    --out "$OUT/$name" --namespace "issue34-$lane" >"$OUT/$name.log" 2>&1 || echo "lane $lane: $name failed" >&2
}

lane0() {
  for job in "4 0" "3 0" "4 1" "2 1" "4 2" "2 2"; do
    set -- $job
    run 0 "exp$1-oracle2-s$2" "$1" "$2" oracle2
  done
}

lane1() {
  run 1 exp4-oracle-s0 4 0 oracle
  for exp in 2 4 1 3; do for ranker in cnn baseline; do run 1 "exp$exp-$ranker-s0" "$exp" 0 "$ranker"; done; done
  # random with one length against three draws from other proposals: no scene-by-scene question
  for exp in 2 4 1 3; do for ranker in cnn baseline; do run 1 "exp$exp-$ranker-s0-l20" "$exp" 0 "$ranker" 0.2; done; done
  run 1 exp2-oracle-s0 2 0 oracle
  for exp in 1 2 3 4; do run 1 "exp$exp-random-s0" "$exp" 0 random; done
  for exp in 1 3; do run 1 "exp$exp-oracle-s0" "$exp" 0 oracle; done
  for seed in 1 2; do for exp in 2 4; do run 1 "exp$exp-oracle-s$seed" "$exp" "$seed" oracle; done; done
}

lane2() {
  run 2 exp2-oracle2-s0 2 0 oracle2
  run 2 exp1-oracle2-s0 1 0 oracle2
}

for lane in $LANES; do "lane$lane" & done
wait
echo "all runs done" >&2
