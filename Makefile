# viewsel: `make run` sets up and runs the case study end to end; `make test` sets up and runs the tests.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.viewsel-installed
CONFIG ?= configs/case_study.yaml
RUN_DIR ?= runs/$(basename $(notdir $(CONFIG)))
# SET="KEY=VALUE KEY=VALUE": config overrides for every command of the run (each becomes a --set; no spaces
# inside one), e.g. make run SET="visibility.epsilon=0.15 simulate.enabled=false"
SET ?=
SETARGS := $(foreach s,$(SET),--set $(s))

.PHONY: setup test run chain run-all scenarios experiments bench samples wheel wheel-check clean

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
	@+$(MAKE) --no-print-directory chain

# The chain without set-up: config stamps, extract-bim + plan, every op's stages, the summary (Table 3).
# The sub-makes are marked with '+' (the variable hides $(MAKE) from make), so under -j they share this make's
# jobserver and ops run side by side.
CHAIN = $(MAKE) --no-print-directory --output-sync=target -f mk/run.mk CONFIG=$(CONFIG) RUN_DIR=$(RUN_DIR) VIEWSEL=$(BIN)/viewsel SETARGS='$(SETARGS)'
chain:
	@$(BIN)/python mk/config_stamps.py $(CONFIG) $(RUN_DIR)/.make $(SET)
	@+$(CHAIN) plan
	@+$(CHAIN) ops
	@$(BIN)/viewsel summarize $(RUN_DIR) --config $(CONFIG) $(SETARGS)

# The same run in one process (viewsel run-all), with progress bars.
run-all: setup
	$(BIN)/viewsel run-all $(CONFIG) --out $(RUN_DIR) $(SETARGS)

# The ten scenarios of the paper's section 6, each through run-all into runs/<scenario>/.
SCENARIOS := $(sort $(wildcard configs/scenarios/*.yaml))
scenarios: setup
	@set -e; for c in $(SCENARIOS); do $(BIN)/viewsel run-all $$c; done

# The case study and the ten scenarios beside the paper's Tables 3-6 and figures (docs/experiments/), and the
# README's tables rewritten from them; runs go to runs/experiments/.
experiments: setup
	$(BIN)/viewsel experiments --out docs/experiments --runs runs/experiments --readme README.md $(SETARGS)

bench: setup
	$(BIN)/python bench/run_bench.py

samples: setup
	$(BIN)/python bim_samples/build_samples.py

# The wheel (dist/), and the proof that it runs on its own: installed into a fresh venv (every dependency from
# PyPI, a few minutes), it copies the case study out and runs it end to end, outside the repository.
wheel: setup
	$(BIN)/python -m pip wheel --no-deps --no-build-isolation -q -w dist .
WHEEL_CHECK ?= /tmp/viewsel-wheel-check
wheel-check: wheel
	rm -rf $(WHEEL_CHECK) && $(PYTHON) -m venv $(WHEEL_CHECK)/venv
	$(WHEEL_CHECK)/venv/bin/python -m pip install -q --disable-pip-version-check $$(ls -t dist/viewsel-*.whl | head -1)
	cd $(WHEEL_CHECK) && venv/bin/viewsel example case_study x && venv/bin/viewsel run-all x/case_study.yaml --out run --set simulate.enabled=false

clean:
	rm -rf runs .pytest_cache dist
