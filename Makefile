# One command each: `make evaluate` (set-up + the paper policy on paper-sphere), `make test`
# (set-up + the whole test suite) and `make docs` (set-up + the documentation site into site/).
# Set-up is a local virtual environment in .venv, every package at the exact version of
# constraints.txt (`make constraints` renews the pins).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PINS := constraints.txt

.PHONY: setup evaluate test lint docs bench wheel constraints clean

$(STAMP): pyproject.toml $(PINS)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip -c $(PINS)
	# The CPU build of torch first: an unpinned torch would pull a multi-GB CUDA build.
	$(PY) -m pip install --quiet torch==2.13.0 -c $(PINS)
	$(PY) -m pip install --quiet -c $(PINS) -e '.[rl,dev,video,ray,rllib,physics]'
	# Compile the numba kernels now (cached on disk), not in the first episode.
	$(PY) -m swarm_env.kernels.warmup
	touch $(STAMP)

setup: $(STAMP)

evaluate: $(STAMP)
	$(PY) evaluate.py --policy paper $(ARGS)

# The suite in one pytest worker per core, at most 4 (each worker holds its own episodes and
# Ray cluster); PYTEST_ARGS="-n 0" runs it in one process.
PYTEST_ARGS ?= -n $(shell $(PYTHON) -c 'import os; print(min(4, os.cpu_count() or 1))')

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest $(PYTEST_ARGS)

lint: $(STAMP)
	$(PY) -m ruff check .

# The documentation site (mkdocs.yml, docs/) into site/; any warning fails the build.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict

# The wheel of a release, into dist/: the portable kernel tier first (the kernels compiled for the
# platform's baseline CPU, swarm_env/kernels/portable.py), so that a fresh install's first run loads
# them instead of waiting for numba.
wheel: $(STAMP)
	$(PY) -m swarm_env.kernels.portable
	$(PY) -m pip wheel --no-deps --no-build-isolation --quiet -w dist .

bench: $(STAMP)
	# (vmas and its own dependencies are not pinned: benchmarks only.)
	$(PY) -m pip install --quiet -c $(PINS) -e '.[rl,dev,bench]'
	$(PY) benchmarks/bench_env.py
	$(PY) benchmarks/bench_vector.py
	$(PY) benchmarks/bench_paper_episode.py

# The newest versions pyproject.toml allows, resolved in a scratch venv and pinned into
# constraints.txt (its comment header kept; torch's +cpu label dropped: ==X matches X+cpu).
# Run `make test` after it and commit constraints.txt with the changes it needed.
constraints:
	rm -rf .venv-pins
	$(PYTHON) -m venv .venv-pins
	.venv-pins/bin/python -m pip install --quiet --upgrade pip
	.venv-pins/bin/python -m pip install --quiet torch==2.13.0
	.venv-pins/bin/python -m pip install --quiet -e '.[rl,dev,video,ray,rllib,physics]'
	{ grep '^#' $(PINS); .venv-pins/bin/python -m pip freeze --all --exclude-editable \
		| grep -v '^wheel==' | sed 's/+[A-Za-z0-9.]*$$//' | sort -f; } > $(PINS).new
	mv $(PINS).new $(PINS)
	rm -rf .venv-pins

clean:
	rm -rf $(VENV) .venv-pins .pytest_cache .ruff_cache site
