# viewsel's stage chain as file targets; the Makefile's `chain` target runs it in two passes:
#   make -f mk/run.mk plan   extract-bim and plan (the op folders exist only after plan)
#   make -f mk/run.mk ops    per op: sample-poses -> filter -> optimize -> visibility -> allocate -> simulate
# Needs CONFIG, RUN_DIR and VIEWSEL, and the config stamps of mk/config_stamps.py in $(RUN_DIR)/.make.
# Independent ops' selection chains run side by side under -j; allocate waits for the previous op's
# assignment.json, since the robots start where that op left them.

STAMPS := $(RUN_DIR)/.make
include $(STAMPS)/vars.mk

SCENE := $(RUN_DIR)/bim/scene.json
PLAN  := $(RUN_DIR)/ops/plan.manifest.json
RUN   := $(VIEWSEL)

.PHONY: plan ops

plan: $(PLAN)

$(SCENE): $(BIM_FILE) $(STAMPS)/extract-bim.json
	$(RUN) extract-bim $(BIM_FILE) --out $(RUN_DIR) --config $(CONFIG)

$(PLAN): $(SCENE) $(STAMPS)/plan.json
	$(RUN) plan $(RUN_DIR) --config $(CONFIG)

OPS  := $(patsubst %/op.json,%,$(sort $(wildcard $(RUN_DIR)/ops/[0-9]*/op.json)))
ASGS := $(addsuffix /assignment.json,$(OPS))

# $(1): the op folder; $(2): the previous op's assignment.json (empty for the first op)
define op_rules
$(1)/poses.npz: $(1)/trajectory.npz $(STAMPS)/sample-poses.json
	$(RUN) sample-poses $(1) --config $(CONFIG)
$(1)/candidates.npz: $(1)/poses.npz $(STAMPS)/filter.json
	$(RUN) filter $(1) --config $(CONFIG)
$(1)/pareto.json: $(1)/candidates.npz $(STAMPS)/optimize.json
	$(RUN) optimize $(1) --config $(CONFIG)
$(1)/selection.json: $(1)/pareto.json $(STAMPS)/visibility.json
	$(RUN) visibility $(1) --config $(CONFIG)
$(1)/assignment.json: $(1)/selection.json $(2) $(SCENE) $(STAMPS)/allocate.json
	$(RUN) allocate $(1) --config $(CONFIG)
$(1)/sim/simulation.json: $(1)/assignment.json $(STAMPS)/simulate.json
	$(RUN) simulate $(1) --config $(CONFIG)
endef

$(foreach i,$(shell seq 1 $(words $(OPS))),$(eval $(call op_rules,$(word $(i),$(OPS)),$(if $(filter-out 1,$(i)),$(word $(shell expr $(i) - 1),$(ASGS))))))

SIMS := $(if $(SIMULATE),$(addsuffix /sim/simulation.json,$(OPS)))

ops: $(ASGS) $(SIMS)
	@test -n "$(OPS)" || { echo "error: $(RUN_DIR)/ops holds no op folders; run the plan pass first" >&2; exit 2; }
