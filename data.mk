# Recipes that recompute the cached results in data/ (slow). Run with `make data`, or one
# result with `make -f data.mk data/<path>`. data/MANIFEST.md lists each result with its scale
# and wall time. Add a target per result and list it in DATA_TARGETS.

VENV := .venv
SOFTREGEN := $(VENV)/bin/softregen
PY := $(VENV)/bin/python

DATA_TARGETS := data/morphologies/walker.vxa
DATA_TARGETS += evolution-2d evolution-3d

.PHONY: all
all: $(DATA_TARGETS)

# The best-moving body of Voxelyze's 3D reference set, as a .vxa for pictures and VoxCad.
data/morphologies/walker.vxa: reference/voxelyze/voxelyze_3d_calibration.json
	mkdir -p $(@D)
	$(SOFTREGEN) convert "$<#3d-1-047" $@

# --- evolution (issue 5; Figs. 3-4). Each run folder is made, or resumed, by `softregen
# evolve`; each run's best robot is then simulated with its trajectory recorded. The scale is
# far below the paper's (data/MANIFEST.md says what was run and how long it took).
EVO := data/evolution
EVO_2D := $(EVO)/demo_2d_ff_p50_g30_s0 $(foreach s,0 1 2,$(foreach n,ff lstm,$(EVO)/2d_$(n)_p30_g20_s$(s)))
EVO_3D := $(foreach s,0 1,$(foreach n,ff lstm,$(EVO)/3d_$(n)_p12_g8_s$(s)))

.PHONY: evolution-2d evolution-3d
evolution-2d: $(addsuffix /best_trajectory.npz,$(EVO_2D))
evolution-3d: $(addsuffix /best_trajectory.npz,$(EVO_3D))

# Folder names encode the run: <dim>d_<network>_p<population>_g<generations>_s<seed>.
evo_dim = $(firstword $(subst d_, ,$(notdir $(1))))
evo_field = $(patsubst $(2)%,%,$(filter $(2)%,$(subst _, ,$(notdir $(1)))))

$(EVO)/%/final_population.npz:
	$(SOFTREGEN) evolve --quiet --dim $(call evo_dim,$*) --network $(word 2,$(subst _, ,$(notdir $*))) \
	  --population $(call evo_field,$*,p) --generations $(call evo_field,$*,g) --seed $(call evo_field,$*,s) \
	  --out $(@D)

# The longer 2D run of Fig. 3c ("evolution works"), named apart from the ff-vs-lstm runs.
$(EVO)/demo_2d_ff_p50_g30_s0/final_population.npz:
	$(SOFTREGEN) evolve --quiet --dim 2 --network ff --population 50 --generations 30 --seed 0 --out $(@D)

$(EVO)/%/best_trajectory.npz: $(EVO)/%/final_population.npz
	$(SOFTREGEN) grow $(@D) --out $(@D)/best.vxa --trajectory $@
