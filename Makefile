# Set-up and the two entry points of the README. `make compare` / `make test` do everything on a
# fresh machine: a virtual environment, the CPU build of torch first (a local wheel; otherwise
# pip pulls a multi-GB CUDA build through stable-baselines3), then the project with its extras.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: compare demo test lint mutation clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[rl,study,distributed,dev]"
	touch $@

compare: $(BIN)/.installed
	$(BIN)/python scripts/compare_agents.py

demo: $(BIN)/.installed
	$(BIN)/python scripts/demo.py

test: $(BIN)/.installed
	$(BIN)/python -m pytest -q

lint: $(BIN)/.installed
	$(BIN)/ruff check . && $(BIN)/ruff format --check . && $(BIN)/mypy

# Not part of CI: about an hour on 2 cores; scores and equivalent mutants in docs/testing.md
mutation: $(BIN)/.installed
	$(BIN)/pip install --quiet -e ".[mutation]"
	$(BIN)/python scripts/mutation.py

clean:
	rm -rf $(VENV) results build mutants
