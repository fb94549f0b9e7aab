# One command each: `make evaluate` (set-up + the paper policy on paper-sphere) and `make test`
# (set-up + the whole test suite). Set-up is a local virtual environment in .venv.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup evaluate test lint bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# The CPU build of torch first: an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[rl,dev,video]'
	# Compile the numba kernels now (cached on disk), not in the first episode.
	$(PY) -m swarm_env.kernels.warmup
	touch $(STAMP)

setup: $(STAMP)

evaluate: $(STAMP)
	$(PY) evaluate.py --policy paper $(ARGS)

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest $(PYTEST_ARGS)

lint: $(STAMP)
	$(PY) -m ruff check .

bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[rl,dev,bench]'
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_vector.py
	$(PY) benchmarks/bench_paper_episode.py

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
