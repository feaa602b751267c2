#!/usr/bin/env bash
# The paper's experiments with every method, then one table (all rows) and a plot per experiment:
#   bash scripts/experiments.sh [OUT=runs/experiments] [LANES=2]
#   EXPERIMENTS="1 2" METHODS="baseline random" bash scripts/experiments.sh ...   # a subset
#   SEED=1 bash scripts/experiments.sh ...   # the run's seed (docs/protocol.md, "Seeds"; default 0)
#   EXPERIMENTS="shapes4 shapes6" ...        # a name that is not a number: the scene set scenes/NAME
# A method is a ranker, or ranker:weights. A thin wrapper over lanes (docs/deployment.md): per
# method, `singulate up --lanes LANES` with that ranker, then `bench --lanes auto` per experiment
# into OUT/<experiment>-<method>; running the script again resumes them.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/experiments}
LANES=${2:-2}
EXPERIMENTS=${EXPERIMENTS:-1 2 3 4}
METHODS=${METHODS:-cnn baseline random}
SEED=${SEED:-0}
PORT=${PORT:-7477}
SINGULATE=".venv/bin/python -m singulate.cli"   # this checkout's code, even beside an editable install

scene_args() { # a shipped experiment's number, or a scene set's name under scenes/
  if [[ $1 =~ ^[0-9]+$ ]]; then echo "--experiment $1"; else echo "--scenes scenes/$1"; fi
}

mkdir -p "$OUT"
for method in $METHODS; do
  IFS=: read -r ranker weights <<<"$method"
  name_of_method="$ranker${weights:+-$weights}"
  ns="experiments-$name_of_method"
  $SINGULATE up --lanes "$LANES" --ranker "$ranker" ${weights:+--weights "$weights"} --namespace "$ns" \
    --router-port "$PORT" --rerun-port $((PORT + 1)) --out "$OUT/stack-$name_of_method" >"$OUT/stack-$name_of_method.log" 2>&1 &
  up=$!
  until grep -q "stack up" "$OUT/stack-$name_of_method.log"; do   # every lane's services are up
    kill -0 "$up" 2>/dev/null || { echo "the lanes of $name_of_method did not start (see $OUT/stack-$name_of_method.log)" >&2; exit 1; }
    sleep 2
  done
  for exp in $EXPERIMENTS; do
    [[ $exp =~ ^[0-9]+$ ]] && set_name="exp$exp" || set_name=$(basename "$exp")
    echo "$set_name $name_of_method over $LANES lanes" >&2
    # shellcheck disable=SC2046  # scene_args is two words
    $SINGULATE bench $(scene_args "$exp") --ranker "$ranker" ${weights:+--weights "$weights"} --lanes auto \
      --connect "tcp/127.0.0.1:$PORT" --namespace "$ns" --no-recording --seed "$SEED" \
      --out "$OUT/$set_name-$name_of_method" >"$OUT/$set_name-$name_of_method.log" 2>&1 \
      || echo "$set_name $name_of_method failed (see $OUT/$set_name-$name_of_method.log)" >&2
  done
  kill -INT "$up"; wait "$up" || true
done
dirs=()
for d in "$OUT"/*/; do [[ -f $d/results.jsonl ]] && dirs+=("${d%/}"); done
if ((${#dirs[@]})); then $SINGULATE report "${dirs[@]}" --out "$OUT"; fi
