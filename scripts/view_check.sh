#!/usr/bin/env bash
# Look at a run's recording as a person would: the Rerun web viewer in headless Chromium, a
# screenshot of every step of the run's first trial in RUN_DIR/view/ (scripts/view_check.py).
#
#   bash scripts/view_check.sh RUN_DIR            # check what it needs, then shoot
#   bash scripts/view_check.sh --install RUN_DIR  # install what is missing first
#
# Needs Debian's chromium (/usr/bin/chromium) and PyPI's playwright in .venv, used with that
# browser: no `playwright install`, no browser download. Never part of `make test` or CI.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python

install=0
if [[ "${1:-}" == "--install" ]]; then install=1; shift; fi
if [[ $# -lt 1 || "${1:-}" == "-h" || "${1:-}" == "--help" ]]; then
    sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'
    exit 2
fi
run_dir=$1; shift
[[ -x $PY ]] || { echo "no $PY: run 'make setup' first" >&2; exit 1; }
[[ -f $run_dir/recording.rrd && -f $run_dir/results.jsonl ]] || {
    echo "$run_dir has no recording.rrd and results.jsonl (a run directory of singulate trial or bench)" >&2; exit 1; }

missing=()
[[ -x /usr/bin/chromium ]] || missing+=("chromium (Debian: apt-get install chromium)")
$PY -c "import playwright" 2>/dev/null || missing+=("playwright (PyPI, into .venv: .venv/bin/pip install playwright)")
if (( ${#missing[@]} )); then
    if (( ! install )); then
        printf 'missing: %s\n' "${missing[@]}" >&2
        echo "run again with --install to install them (apt-get needs root; no browser is downloaded)" >&2
        exit 1
    fi
    [[ -x /usr/bin/chromium ]] || { apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends chromium; }
    $PY -c "import playwright" 2>/dev/null || .venv/bin/pip install -q playwright
fi
exec $PY scripts/view_check.py "$run_dir" "$@"
