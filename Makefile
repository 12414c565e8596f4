# The README's first two commands: `make demo` and `make test`.
# Each creates .venv (if missing or stale) and installs the project into it.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= out
# make test's pytest workers: the real-process tests (network, docker) run one after
# another on one of them (tests/conftest.py), the other tests on all
TEST_WORKERS ?= 2

.PHONY: demo test lint check bench clean venv beta-sweep

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	$(BIN)/python -m robot.safety_filter.warmup
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/safenav up --out $(OUT)/up

test: $(STAMP)
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadgroup $(PYTEST_ARGS)

beta-sweep: $(STAMP)
	$(BIN)/safenav experiment beta-sweep --out $(OUT)/beta-sweep

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy

check: lint test

bench: $(STAMP)
	$(BIN)/python -m benchmarks.run --out $(OUT)/benchmarks

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
