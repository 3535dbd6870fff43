# Developer entry points. Everything runs inside .venv, created on first use.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.cstr-installed

.PHONY: demo test install lint schema bench clean

install: $(STAMP)

# Re-install only when the packaging metadata changes (the install is editable).
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip
	$(BIN)/python -m pip install -e '.[test]'
	touch $(STAMP)

demo: install
	$(BIN)/cstr solve tasks/assembly.json -o result.json

test: install
	$(BIN)/pytest -q

lint: install
	$(BIN)/ruff check .

# Regenerate the committed JSON Schemas from the pydantic models.
schema: install
	$(BIN)/python -m cstr.schemas.export

# The thesis' evaluation tables beside the peers (README, "Benchmarks"): report/report.md.
# Each scenario samples for at most BENCH_MAX_TIME s, so the run takes under 10 minutes
# on a 2-core machine; `$(BIN)/cstr bench --samples 10000` gives the thesis' counts.
# The pytest-benchmark micro-benchmarks: `$(BIN)/pytest benchmarks --benchmark-only`.
BENCH_STAMP    := $(VENV)/.cstr-bench-installed
BENCH_MAX_TIME ?= 20

$(BENCH_STAMP): $(STAMP)
	$(BIN)/python -m pip install -e '.[bench]'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(BIN)/cstr bench --max-time $(BENCH_MAX_TIME) -o report

clean:
	rm -rf build dist *.egg-info result.json .pytest_cache .ruff_cache .hypothesis .benchmarks
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +
	rm -f $(STAMP)
