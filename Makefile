# viewsel: `make run` sets up and runs the case study end to end; `make test` sets up and runs the tests.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.viewsel-installed
CONFIG ?= configs/case_study.yaml
RUN_DIR ?= runs/$(basename $(notdir $(CONFIG)))

.PHONY: setup test run chain run-all scenarios bench samples clean

setup: $(STAMP)

# Re-installs only when the package metadata changes; an editable install picks up code changes by itself.
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --disable-pip-version-check --upgrade pip
	$(BIN)/python -m pip install -q --disable-pip-version-check -e '.[dev]'
	@echo "compiling the mesh visibility model's kernels (once per machine, about 30 s; cached in pipeline/__pycache__)"
	$(BIN)/python -c "from viewsel.pipeline import fancast; fancast.warm()"
	@touch $@

# Two workers on the two cores; the tests of one shared run (tests/conftest.py) stay on one worker.
PYTEST_FLAGS ?= -n 2 --dist loadgroup
test: setup
	$(BIN)/python -m pytest $(PYTEST_FLAGS)

# `make run` builds the run from the single stage commands as file targets (mk/run.mk), so
# `make -j2 run` runs independent ops side by side and re-runs only what is stale.
run: setup
	@$(MAKE) --no-print-directory chain

# The chain without set-up: config stamps, extract-bim + plan, every op's stages, the summary (Table 3).
CHAIN = $(MAKE) --no-print-directory --output-sync=target -f mk/run.mk CONFIG=$(CONFIG) RUN_DIR=$(RUN_DIR) VIEWSEL=$(BIN)/viewsel
chain:
	@$(BIN)/python mk/config_stamps.py $(CONFIG) $(RUN_DIR)/.make
	@$(CHAIN) plan
	@$(CHAIN) ops
	@$(BIN)/viewsel summarize $(RUN_DIR) --config $(CONFIG)

# The same run in one process (viewsel run-all), with progress bars.
run-all: setup
	$(BIN)/viewsel run-all $(CONFIG) --out $(RUN_DIR)

# The ten scenarios of the paper's section 6, each through run-all into runs/<scenario>/.
SCENARIOS := $(sort $(wildcard configs/scenarios/*.yaml))
scenarios: setup
	@set -e; for c in $(SCENARIOS); do $(BIN)/viewsel run-all $$c; done

bench: setup
	$(BIN)/python bench/run_bench.py

samples: setup
	$(BIN)/python bim_samples/build_samples.py

clean:
	rm -rf runs .pytest_cache
