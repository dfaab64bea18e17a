# viewsel's stage chain as file targets; the Makefile's `chain` target runs it in two passes:
#   make -f mk/run.mk plan   extract-bim and plan (the op folders exist only after plan)
#   make -f mk/run.mk ops    per op, every per-op stage of the registry (src/viewsel/run/registry.py) in order
# Needs CONFIG, RUN_DIR and VIEWSEL (SETARGS: --set overrides for every command), and the config stamps and stage table that mk/config_stamps.py
# writes to $(RUN_DIR)/.make (vars.mk: OP_STAGES, and per stage OUT.<s>, DEP.<s>, RUNDEP.<s>, PREV.<s>).
# Independent ops' selection chains run side by side under -j; allocate waits for the previous op's
# assignment.json, since the robots start where that op left them (its PREV prerequisite).

STAMPS := $(RUN_DIR)/.make
include $(STAMPS)/vars.mk

SCENE := $(RUN_DIR)/bim/scene.json
PLAN  := $(RUN_DIR)/ops/plan.manifest.json
RUN   := $(VIEWSEL)

.PHONY: plan ops

plan: $(PLAN)

$(SCENE): $(BIM_FILE) $(STAMPS)/extract-bim.json
	$(RUN) extract-bim $(BIM_FILE) --out $(RUN_DIR) --config $(CONFIG) $(SETARGS)

$(PLAN): $(SCENE) $(STAMPS)/plan.json
	$(RUN) plan $(RUN_DIR) --config $(CONFIG) $(SETARGS)

OPS := $(patsubst %/op.json,%,$(sort $(wildcard $(RUN_DIR)/ops/[0-9]*/op.json)))

# $(1): the op folder; $(2): the previous op folder (empty for the first op); $(3): the stage
define stage_rule
$(1)/$(OUT.$(3)): $(addprefix $(1)/,$(DEP.$(3))) $(addprefix $(RUN_DIR)/,$(RUNDEP.$(3))) $(if $(2),$(addprefix $(2)/,$(PREV.$(3)))) $(STAMPS)/$(3).json
	$(RUN) $(3) $(1) --config $(CONFIG) $(SETARGS)
endef

prev_op = $(if $(filter-out 1,$(1)),$(word $(shell expr $(1) - 1),$(OPS)))
$(foreach i,$(shell seq 1 $(words $(OPS))),$(foreach s,$(OP_STAGES),$(eval $(call stage_rule,$(word $(i),$(OPS)),$(call prev_op,$(i)),$(s)))))

ops: $(foreach o,$(OPS),$(foreach s,$(OP_STAGES),$(o)/$(OUT.$(s))))
	@test -n "$(OPS)" || { echo "error: $(RUN_DIR)/ops holds no op folders; run the plan pass first" >&2; exit 2; }
