# viewsel: `make run` sets up and runs the case study end to end; `make test` sets up and runs the tests.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.viewsel-installed
CONFIG ?= configs/case_study.yaml
RUN_DIR ?= runs/$(basename $(notdir $(CONFIG)))

.PHONY: setup test run bench samples clean

setup: $(STAMP)

# Re-installs only when the package metadata changes; an editable install picks up code changes by itself.
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check --upgrade pip
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[dev]'
	@touch $@

test: setup
	$(BIN)/python -m pytest

run: setup
	$(BIN)/viewsel run-all $(CONFIG) --out $(RUN_DIR)

bench: setup
	$(BIN)/python bench/run_bench.py

samples: setup
	$(BIN)/python bim_samples/build_samples.py

clean:
	rm -rf runs .pytest_cache
