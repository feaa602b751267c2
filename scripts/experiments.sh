#!/usr/bin/env bash
# The paper's experiments 1-4 with every method, then one table and a plot per experiment:
#   bash scripts/experiments.sh [OUT=runs/experiments] [LANES=2]
# Each (experiment, method) is one run directory under OUT; running the script again resumes
# them. LANES runs go side by side, each with its own private stack (namespace).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/experiments}
LANES=${2:-2}
SINGULATE=.venv/bin/singulate
METHODS=("cnn aggregated" "cnn vanilla" "baseline -" "random -")
jobs=()
for exp in 1 2 3 4; do
  for method in "${METHODS[@]}"; do
    jobs+=("$exp $method")
  done
done
run_lane() {
  local lane=$1
  for ((i = lane; i < ${#jobs[@]}; i += LANES)); do
    read -r exp ranker weights <<<"${jobs[$i]}"
    local name="exp$exp-$ranker" args=(--ranker "$ranker")
    if [[ $weights != - ]]; then name+="-$weights"; args+=(--weights "$weights"); fi
    echo "lane $lane: $name" >&2
    $SINGULATE bench --experiment "$exp" "${args[@]}" --no-recording --out "$OUT/$name" \
      --namespace "experiments$lane" > "$OUT/$name.log" 2>&1 || echo "lane $lane: $name failed (see $OUT/$name.log)" >&2
  done
}
mkdir -p "$OUT"
for ((lane = 0; lane < LANES; lane++)); do run_lane "$lane" & done
wait
dirs=()
for job in "${jobs[@]}"; do
  read -r exp ranker weights <<<"$job"
  name="exp$exp-$ranker"; [[ $weights != - ]] && name+="-$weights"
  [[ -f $OUT/$name/results.jsonl ]] && dirs+=("$OUT/$name")
done
$SINGULATE report "${dirs[@]}" --out "$OUT"
