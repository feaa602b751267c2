#!/usr/bin/env bash
# The paper's experiments with every method, then one table (all rows) and a plot per experiment:
#   bash scripts/experiments.sh [OUT=runs/experiments] [LANES=2]
#   EXPERIMENTS="1 2" METHODS="baseline random" bash scripts/experiments.sh ...   # a subset
#   SEED=1 bash scripts/experiments.sh ...   # the run's seed (docs/protocol.md, "Seeds"; default 0)
#   EXPERIMENTS="shapes4 shapes6" ...        # a name that is not a number: the scene set scenes/NAME
# A method is a ranker, or ranker:weights. Each (experiment, method) is one run directory under
# OUT, and running the script again resumes them. LANES runs go side by side, each with its own
# private stack (namespace).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/experiments}
LANES=${2:-2}
EXPERIMENTS=${EXPERIMENTS:-1 2 3 4}
METHODS=${METHODS:-cnn:aggregated cnn:vanilla baseline random}
SEED=${SEED:-0}
SINGULATE=".venv/bin/python -m singulate.cli"   # this checkout's code, even beside an editable install
jobs=()
for exp in $EXPERIMENTS; do for method in $METHODS; do jobs+=("$exp:$method"); done; done

run_name() { # exp:ranker[:weights] -> expN-ranker[-weights] (SET-ranker[-weights] for a scene set)
  local exp ranker weights
  IFS=: read -r exp ranker weights <<<"$1"
  [[ $exp =~ ^[0-9]+$ ]] && exp="exp$exp"
  echo "$exp-$ranker${weights:+-$weights}"
}

scene_args() { # a shipped experiment's number, or a scene set's name under scenes/
  if [[ $1 =~ ^[0-9]+$ ]]; then echo "--experiment $1"; else echo "--scenes scenes/$1"; fi
}

run_lane() {
  local lane=$1 i exp ranker weights name
  for ((i = lane; i < ${#jobs[@]}; i += LANES)); do
    IFS=: read -r exp ranker weights <<<"${jobs[$i]}"
    name=$(run_name "${jobs[$i]}")
    echo "lane $lane: $name" >&2
    # shellcheck disable=SC2046  # scene_args is two words
    $SINGULATE bench $(scene_args "$exp") --ranker "$ranker" ${weights:+--weights "$weights"} --no-recording \
      --seed "$SEED" --out "$OUT/$name" --namespace "experiments$lane" >"$OUT/$name.log" 2>&1 \
      || echo "lane $lane: $name failed (see $OUT/$name.log)" >&2
  done
}

mkdir -p "$OUT"
for ((lane = 0; lane < LANES; lane++)); do run_lane "$lane" & done
wait
dirs=()
for d in "$OUT"/*/; do [[ -f $d/results.jsonl ]] && dirs+=("${d%/}"); done
$SINGULATE report "${dirs[@]}" --out "$OUT"
