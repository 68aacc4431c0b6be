# Two commands for a newcomer: `make run` (set up, then run the paper's experiment) and
# `make test` (set up, then lint and run the whole test suite on every core). Both create
# the virtual environment .venv themselves when it is missing or pyproject.toml has changed.
# `make test-fast` is the quick lane: lint, then the unit tests only (no test marked e2e).
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin
EXTRAS ?= train,test,ray,live,mujoco,humanoid,viz,export
comma := ,
STAMP := $(BIN)/.installed-$(subst $(comma),-,$(EXTRAS))

.PHONY: setup run test test-fast lint format clean-venv

# pytest-xdist: one worker per core. Tests run one by one wherever a worker is free, except
# those marked with the same xdist_group (a module sharing one small real run): they stay together.
PYTEST_PARALLEL ?= -n auto --dist loadgroup

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	$(BIN)/python -m pip install -e ".[$(EXTRAS)]"
	touch $@

setup: $(STAMP)

run: setup
	$(BIN)/mirror-imitation run $(ARGS)

lint: setup
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks

test: lint
	$(BIN)/python -m pytest -q $(PYTEST_PARALLEL)

test-fast: lint
	$(BIN)/python -m pytest -q -m "not e2e" $(PYTEST_PARALLEL)

format: setup
	$(BIN)/ruff format src tests benchmarks
	$(BIN)/ruff check --fix src tests benchmarks

clean-venv:
	rm -rf $(VENV)
