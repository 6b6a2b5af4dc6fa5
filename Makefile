# costmap-data: the commands a new user runs. Everything installs into .venv from this repository's own files.
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
BIN := $(VENV)/bin
DEMO_OUT ?= demo-out

.PHONY: install test lint demo reproduce table1 bench clean

$(BIN)/costmap-data: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet "$(TORCH_SPEC)"
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $@

install: $(BIN)/costmap-data

test: install
	$(BIN)/python -m pytest -q

lint: install
	$(BIN)/ruff check costmap_data tests scripts
	$(BIN)/mypy

# The whole pipeline on a synthetic AutoRally-like world (each stage appends its command here).
# synth: 4 runs x 25 s at 40 Hz, 1280x1024 (4,000 frames, ~1.1 GB of ROS1 bags; ~5 min on 2 cores).
demo: install
	$(BIN)/costmap-data synth $(DEMO_OUT)/synth --runs 4 --duration 25 --camera-hz 40 --format ros1 \
		--image-size 1280x1024 --seed 0 --workers 2

clean:
	rm -rf $(VENV) $(DEMO_OUT) .pytest_cache .mypy_cache .ruff_cache
