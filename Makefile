# Quick start: `make run` (a simulated mission) and `make test`. `make lint` runs ruff and mypy (CI runs it first).
# Both create .venv if it is missing and install the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test check lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/agora run --baseline 1 $(ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

check: $(STAMP)  # the fast subset: no whole missions, processes or builds
	$(BIN)/python -m pytest -m "not slow" $(PYTEST_ARGS)

# mypy reads the code as agora.* through build/mypy/agora/, a symlink per top-level folder (see [tool.mypy]
# in pyproject.toml for why): made here, so it exists on a fresh clone.
MYPY_TREE := build/mypy/agora
FOLDERS   := schemas robot_core agents drivers sim deploy

lint: $(STAMP)
	$(BIN)/ruff check .
	mkdir -p $(MYPY_TREE)
	for folder in $(FOLDERS); do ln -sfn ../../../$$folder $(MYPY_TREE)/$$folder; done
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python bench/ticks_per_second.py
	$(BIN)/python bench/bus_ask.py
	$(BIN)/python bench/rle_ratio.py
	$(BIN)/python bench/planner_report.py
	$(BIN)/python bench/vision_classify.py
	$(BIN)/python bench/vision_robots.py
	$(BIN)/python bench/profit_offload.py
	$(BIN)/python bench/arbiter.py
	$(BIN)/python bench/terrain_routes.py
	$(BIN)/python bench/loop_closing.py
	$(BIN)/python bench/loop_compass.py
	$(BIN)/python bench/dead_reckoning.py

clean:
	rm -rf $(VENV) runs .pytest_cache
