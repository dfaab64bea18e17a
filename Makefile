# viewsel: `make run` sets up and runs the case study end to end; `make test` sets up and runs the tests.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
# Every package, the dev extra included, pinned with its hashes (`make lock` refreshes it; docs/dependencies.md).
LOCK   := requirements.lock
STAMP  := $(VENV)/.viewsel-installed
SETUP_LOG := $(VENV)/setup.log
CONFIG ?= src/viewsel/examples/case_study.yaml
RUN_DIR ?= runs/$(basename $(notdir $(CONFIG)))
# SET="KEY=VALUE KEY=VALUE": config overrides for every command of the run (each becomes a --set; no spaces
# inside one), e.g. make run SET="visibility.epsilon=0.15 simulate.enabled=false"
SET ?=
SETARGS := $(foreach s,$(SET),--set $(s))

.PHONY: setup lock docs test test-fast test-latest run chain run-all scenarios adapt experiments bench samples samples-numpy wheel wheel-check clean

setup: $(STAMP)

# Three steps, one line each; pip's own output goes to .venv/setup.log (shown when a step fails). The stamp is
# newer than the lock and pyproject.toml once set-up has finished, so a second `make setup` does nothing.
$(STAMP): $(LOCK) pyproject.toml
	@echo "setup: virtual environment $(VENV) ($$($(PYTHON) --version 2>&1))"
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@echo "setup: installing $(LOCK) exactly (pip --require-hashes) and viewsel itself (editable)"
	@$(BIN)/python -m pip install --require-hashes --no-deps -r $(LOCK) > $(SETUP_LOG) 2>&1 \
	  && $(BIN)/python -m pip install --no-deps --no-build-isolation -e . >> $(SETUP_LOG) 2>&1 \
	  && $(BIN)/python -m pip check >> $(SETUP_LOG) 2>&1 \
	  || { grep -v "is ignored: it is neither a file nor a directory" $(SETUP_LOG) | tail -20 >&2; \
	       echo "error: installing $(LOCK) failed, or it lacks a package pyproject.toml needs (run make lock); the whole log: $(SETUP_LOG)" >&2; exit 1; }
	@echo "setup: compiling the mesh visibility model's and adapt's kernels (numba, once per machine, about 40 s)"
	@$(BIN)/python -c "from viewsel.visibility import fancast; from viewsel.adapt import kernels; from viewsel.navigation import sightlines; fancast.warm(); kernels.warm(); sightlines.warm()"
	@touch $@

# The lock from pyproject.toml's ranges, the newest releases that fit, for every platform (uv pip compile
# --universal); then run the suite, and regenerate the golden files only where a change is meant (docs/dependencies.md).
# It needs only uv (the lock's own, or any where set-up cannot run, say because a locked wheel was withdrawn).
lock:
	@test -x $(BIN)/uv || { test -x $(BIN)/python || $(PYTHON) -m venv $(VENV); $(BIN)/python -m pip install -q uv; }
	$(BIN)/uv pip compile pyproject.toml --extra dev --universal --python-version 3.11 --generate-hashes \
	  --custom-compile-command "make lock" --quiet -o $(LOCK).new
	@if cmp -s $(LOCK).new $(LOCK); then rm $(LOCK).new; echo "lock: $(LOCK) unchanged"; \
	 else mv $(LOCK).new $(LOCK); echo "lock: $(LOCK) rewritten; run make test, and see docs/dependencies.md"; fi

# The manual (docs/) as a site in site/, MkDocs with the Material theme; --strict fails on a broken link or a
# page left out of the nav. tests/test_docs.py builds it too.
# (NO_MKDOCS_2_WARNING: Material 9.8 prints a banner about MkDocs 2 otherwise.)
docs: setup
	@NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict -d site && echo "docs: site/index.html"

# Two workers on the two cores; the tests of one shared run (tests/conftest.py) stay on one worker.
PYTEST_FLAGS ?= -n 2 --dist loadgroup
test: setup
	$(BIN)/python -m pytest $(PYTEST_FLAGS)

# The development loop: every test that runs no pipeline (units, analytic scenes, formats, the CLI's errors).
test-fast: setup
	$(BIN)/python -m pytest $(PYTEST_FLAGS) -m "not slow"

# The suite against the newest releases pyproject.toml allows, without the lock, in its own venv (its own numba
# cache too). The golden byte check is expected to differ there (reported, not failed); the value check holds.
LATEST := .venv-latest
test-latest:
	@echo "test-latest: a fresh $(LATEST) with the newest releases (no lock)"
	@rm -rf $(LATEST) && $(PYTHON) -m venv $(LATEST)
	@$(LATEST)/bin/python -m pip install -e '.[dev]' > $(LATEST)/setup.log 2>&1 \
	  || { tail -20 $(LATEST)/setup.log >&2; echo "error: installing the newest releases failed ($(LATEST)/setup.log)" >&2; exit 1; }
	@echo "test-latest: the releases installed there that differ from $(LOCK):"
	@$(LATEST)/bin/python tests/lockfile.py $(LOCK)
	@NUMBA_CACHE_DIR=$(CURDIR)/$(LATEST)/numba-cache $(LATEST)/bin/python -c "from viewsel.visibility import fancast; from viewsel.adapt import kernels; from viewsel.navigation import sightlines; fancast.warm(); kernels.warm(); sightlines.warm()"
	NUMBA_CACHE_DIR=$(CURDIR)/$(LATEST)/numba-cache VIEWSEL_GOLDEN_BYTES=may-differ $(LATEST)/bin/python -m pytest $(PYTEST_FLAGS)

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
SCENARIOS := $(sort $(wildcard src/viewsel/examples/scenarios/*.yaml))
scenarios: setup
	@set -e; for c in $(SCENARIOS); do $(BIN)/viewsel run-all $$c; done

# The adaptation scenarios (D-1: a worker crossing a camera's view, D-2: a pallet set down), each through run-all
# into runs/D-N/ with its adapt.intrusions answered and the render's check (docs/adapt.md).
ADAPT_SCENARIOS := $(sort $(wildcard src/viewsel/examples/adapt/*.yaml))
adapt: setup
	@set -e; for c in $(ADAPT_SCENARIOS); do $(BIN)/viewsel run-all $$c; done

# The case study and the ten scenarios beside the paper's Tables 3-6 and figures (docs/experiments/), and the
# docs/results.md's tables rewritten from them; runs go to runs/experiments/.
experiments: setup
	$(BIN)/viewsel experiments --out docs/experiments --runs runs/experiments --readme docs/results.md $(SETARGS)

bench: setup
	$(BIN)/python bench/run_bench.py

samples: setup
	$(BIN)/python src/viewsel/examples/bim/build_samples.py

# The sample builder under another numpy release (NUMPY=2.2.6, installed beside .venv's packages, not into them):
# it must write the committed files byte for byte (the IFC's numbers are rounded, src/viewsel/examples/bim/build_samples.py).
NUMPY ?= 2.2.6
samples-numpy: setup
	@$(BIN)/python -m pip install -q --target $(VENV)/numpy-$(NUMPY) numpy==$(NUMPY) > $(VENV)/numpy-$(NUMPY).log 2>&1 \
	  || { tail -5 $(VENV)/numpy-$(NUMPY).log >&2; exit 1; }
	@PYTHONPATH=$(VENV)/numpy-$(NUMPY) $(BIN)/python -c "import numpy; print('samples-numpy: the builder under numpy', numpy.__version__)"
	PYTHONPATH=$(VENV)/numpy-$(NUMPY) $(BIN)/python -m pytest -q -p no:cacheprovider tests/test_samples.py \
	  -k "committed_samples_are_what or last_bit_noise"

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
	rm -rf runs .pytest_cache dist site $(LATEST)
