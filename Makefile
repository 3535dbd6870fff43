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

bench: install
	@if [ -d benchmarks ]; then $(BIN)/pytest benchmarks -q --benchmark-only; \
	else echo "no benchmarks/ folder yet"; fi

clean:
	rm -rf build dist *.egg-info result.json .pytest_cache .ruff_cache .hypothesis .benchmarks
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +
	rm -f $(STAMP)
