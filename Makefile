# Quick start: `make demo` (the stack on a scene, watched in Rerun) and `make test`.
# Both create or reuse .venv and install only what is missing.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
SCENE ?= scenes/exp1/023.json
RANKER ?= cnn
DEMO_ARGS ?= --viewer

.PHONY: setup demo test snapshot bench clean

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/ensure_vulkan.sh
	bash scripts/ensure_vulkan.sh
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	$(PY) -c "import cv2, sapien, zenoh, rerun, ompl, pr2_ikfast, scipy, matplotlib, torch"
	$(VENV)/bin/ruff --version
	touch $(STAMP)

# one 4-object trial with the default learned ranker (cnn, weights convex-g8-ownm), watched live in the
# browser link it prints; then how it ended and how to open the recording
demo: $(STAMP)
	$(VENV)/bin/singulate trial --scene $(SCENE) --ranker $(RANKER) $(DEMO_ARGS)

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(PY) -m pytest -q

snapshot: $(STAMP)
	$(VENV)/bin/singulate snapshot --scene $(SCENE) --out runs/snapshot

bench: $(STAMP)
	$(PY) benchmarks/bench_frames.py
	$(PY) benchmarks/bench_perception.py
	$(PY) benchmarks/bench_planner.py
	$(PY) benchmarks/bench_trial.py

clean:
	rm -rf $(VENV) .pytest_cache
