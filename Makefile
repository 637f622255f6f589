# Set-up and the two entry points of the README. `make compare` / `make test` do everything on a
# fresh machine: a virtual environment, the CPU build of torch first (a local wheel; otherwise
# pip pulls a multi-GB CUDA build through stable-baselines3), then every dependency at the
# version of the lock (requirements.lock, made by pip-tools' pip-compile: `make lock`), then
# the project itself, editable, with nothing more resolved.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PIP_VERSION := 26.3.1
PIP_TOOLS_VERSION := 7.7.0
EXTRAS := rl study distributed zoo video dev
export MUJOCO_GL ?= egl

.PHONY: compare demo test lint lock mutation clean

$(BIN)/.installed: pyproject.toml requirements.lock
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet pip==$(PIP_VERSION)
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -r requirements.lock
	$(BIN)/pip install --quiet --no-deps --no-build-isolation -e .
	$(BIN)/pip check
	touch $@

# The lock: `make lock` after changing a dependency in pyproject.toml (existing pins are kept
# where they still fit); `make lock LOCK_FLAGS=--upgrade` to move every pin to the newest
# release, then run make test and make lint before committing it. pip-tools runs in a venv of
# its own, so its dependencies never enter the project's.
LOCK_VENV := .venv-lock
lock:
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/pip install --quiet pip==$(PIP_VERSION) pip-tools==$(PIP_TOOLS_VERSION)
	$(LOCK_VENV)/bin/pip-compile --quiet $(LOCK_FLAGS) --strip-extras --allow-unsafe \
		--no-emit-index-url --no-emit-find-links $(addprefix --extra ,$(EXTRAS)) \
		--constraint constraints.in --output-file requirements.lock pyproject.toml

compare: $(BIN)/.installed
	$(BIN)/python scripts/compare_agents.py

demo: $(BIN)/.installed
	$(BIN)/python scripts/demo.py

# The suite on TEST_WORKERS processes (pytest-xdist; each test file stays on one, so its
# module fixtures are built once): 2 halves its wall time on a 2-core machine
TEST_WORKERS ?= 2
test: $(BIN)/.installed
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=15

lint: $(BIN)/.installed
	$(BIN)/ruff check . && $(BIN)/ruff format --check . && $(BIN)/mypy

# Not part of CI: about an hour on 2 cores; scores and equivalent mutants in docs/testing.md
mutation: $(BIN)/.installed
	$(BIN)/pip install --quiet --constraint requirements.lock -e ".[mutation]"  # the lock kept
	$(BIN)/python scripts/mutation.py

clean:
	rm -rf $(VENV) $(LOCK_VENV) results build mutants
