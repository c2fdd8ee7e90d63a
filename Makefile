# One venv, one install step; every target below installs what it needs first.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
# The CPU build of torch that lies on this machine's disk; pinned first so pip never fetches CUDA wheels.
TORCH   ?= torch==2.13.0
STAMP   := $(VENV)/.installed
JOBS    ?= auto

.PHONY: install demo test bench bench-tests lint clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q "$(TORCH)"
	$(BIN)/python -m pip install -q -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

## The main job on the embedded default: procedural sequence -> canonical reference -> validate -> info -> PNG.
demo: $(STAMP)
	$(BIN)/interprior demo --out demo_out

## The unit and integration tests (slow ones excluded; see bench-tests).
test: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

## Tests marked slow, then every benchmark script (each prints a table and writes JSON under benchmarks/results/).
bench-tests: $(STAMP)
	$(BIN)/python -m pytest -q -m slow

bench: $(STAMP)
	for b in benchmarks/bench_*.py; do $(BIN)/python $$b || exit 1; done

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) demo_out .pytest_cache
