# Recipes that recompute the cached results in data/ (slow). Run with `make data`, or one
# result with `make -f data.mk data/<path>`. data/MANIFEST.md lists each result with its scale
# and wall time. Add a target per result and list it in DATA_TARGETS.
#
# Two long runs side by side (`make -f data.mk -j2 ...`) should take one core each:
#   SOFTREGEN_THREADS=1 OMP_NUM_THREADS=1 make -f data.mk -j2 paper-pipeline
# (the simulator's and torch's threads; results do not depend on them). With both on every
# core, torch's spinning threads and the simulator's slowed each other several-fold (a
# generation of the ff robust run took 53.5 s beside a regen-evolve run, 13.1 s alone).

# Prerequisites on files are order-only (`| file`): on a fresh clone every file has the time of
# the checkout, so a normal prerequisite would make a cached result look older than its inputs
# and redo it. A result is made only when it is missing; to redo one, remove it (the run folders
# record the code version and settings that made them). `make -f data.mk -n` lists what is missing.

VENV := .venv
SOFTREGEN := $(VENV)/bin/softregen
PY := $(VENV)/bin/python

DATA_TARGETS := data/morphologies/walker.vxa
DATA_TARGETS += evolution-2d evolution-3d
DATA_TARGETS += $(foreach b,legged-038 legged-025 walker-047,data/regen/$(b)/eval.json)
DATA_TARGETS += $(foreach b,legged-038 legged-025 walker-047,data/regen_evolved/$(b)/locomotion.json)
DATA_TARGETS += data/sim_fidelity/3d.json

.PHONY: all
all: $(DATA_TARGETS)

# The best-moving body of Voxelyze's 3D reference set, as a .vxa for pictures and VoxCad.
data/morphologies/walker.vxa: | reference/voxelyze/voxelyze_3d_calibration.json
	mkdir -p $(@D)
	$(SOFTREGEN) convert "$(firstword $|)#3d-1-047" $@

# --- evolution (issue 5; Figs. 3-4). Each run folder is made, or resumed, by `softregen
# evolve`; each run's best robot is then simulated with its trajectory recorded. Most runs are
# far below the paper's scale (data/MANIFEST.md says what was run and how long it took).
EVO := data/evolution
# 2d_ff_p300_g500_s0 is one run at the paper's scale (population 300, 500 generations: about
# an hour on the 2-core machine), for Figs. 3a and 3c.
EVO_2D := $(EVO)/2d_ff_p300_g500_s0 $(EVO)/demo_2d_ff_p50_g30_s0 \
  $(foreach s,0 1 2 3 4 5,$(foreach n,ff lstm,$(EVO)/2d_$(n)_p30_g20_s$(s)))
# 3d_ff_p100_g300_s0 is one run at the paper's scale (population 100, 300 generations: about
# 1.8 h on the 2-core machine), for Fig. 4a and first in 4c.
EVO_3D := $(EVO)/3d_ff_p100_g300_s0 $(foreach s,0 1 2 3,$(foreach n,ff lstm,$(EVO)/3d_$(n)_p12_g8_s$(s)))

.PHONY: evolution-2d evolution-3d
evolution-2d: $(addsuffix /best_trajectory.npz,$(EVO_2D))
evolution-3d: $(addsuffix /best_trajectory.npz,$(EVO_3D))

# Folder names encode the run: <dim>d_<network>_p<population>_g<generations>_s<seed>.
evo_dim = $(firstword $(subst d_, ,$(notdir $(1))))
evo_field = $(patsubst $(2)%,%,$(filter $(2)%,$(subst _, ,$(notdir $(1)))))

# A run's best_trajectory.npz exists only once its evolution finished: `softregen evolve`
# resumes a stopped run (and does nothing for a finished one), then the best robot is
# simulated with its trajectory recorded.
$(EVO)/%/best_trajectory.npz:
	$(SOFTREGEN) evolve --quiet --dim $(call evo_dim,$*) --network $(word 2,$(subst _, ,$(notdir $*))) \
	  --population $(call evo_field,$*,p) --generations $(call evo_field,$*,g) --seed $(call evo_field,$*,s) \
	  --out $(@D)
	$(SOFTREGEN) grow $(@D) --out $(@D)/best.vxa --trajectory $@

# The longer 2D run of Fig. 3c ("evolution works"), named apart from the ff-vs-lstm runs.
$(EVO)/demo_2d_ff_p50_g30_s0/best_trajectory.npz:
	$(SOFTREGEN) evolve --quiet --dim 2 --network ff --population 50 --generations 30 --seed 0 --out $(@D)
	$(SOFTREGEN) grow $(@D) --out $(@D)/best.vxa --trajectory $@

# --- differentiable regeneration (paper section 4.2; Figs 6-8, Tables 2-3) ---------------
# One folder per target body: train-regen with its defaults (Algorithm 1 on the released
# network; the departures are listed in the README's regeneration section: the last layer
# starting at zero, the seed on the body, the alive-channel and overflow terms, gradient
# normalisation, lr 2e-3; it stops once the training batches' mean similarity over 200 steps
# reaches 0.999, within the paper's 20,000-step budget, and restarts after a dead pool),
# resumable (rerun the same command after an interruption), then regrow --damage all (growth,
# six cuts, stability, locomotion).
REGEN := data/regen
LEGGED := reference/voxelyze/voxelyze_3d_legged_calibration.json
BLOBS := reference/voxelyze/voxelyze_3d_calibration.json
REGEN_TRAIN = $(SOFTREGEN) train-regen --largest-component --threads 1 --checkpoint-every 100 --quiet
# The three cached runs were trained before issue 11 changed the defaults; their recipes name the
# settings they ran with (the authors' N(0, 0.1) last layer, the seed at the centre, no restarts,
# and their own budgets and seeds: legged-025's pool died at step 8 with seed 0). Today's code
# reruns them up to float rounding (the compiled loops' summation order changed after they ran:
# legged-038's loss agrees to 1.2e-6 over its first 40 steps).
REGEN_BEFORE_11 = --last-layer-init normal --seed-placement centre --max-restarts 0 --dead-patience 0

$(REGEN)/legged-038/model.pt: | $(LEGGED)
	$(REGEN_TRAIN) $(REGEN_BEFORE_11) "$(firstword $|)#3d-legged-11-038" --seed 0 --steps 1500 --out $(@D)
$(REGEN)/legged-025/model.pt: | $(LEGGED)
	$(REGEN_TRAIN) $(REGEN_BEFORE_11) "$(firstword $|)#3d-legged-11-025" --seed 1 --steps 1500 --out $(@D)
$(REGEN)/walker-047/model.pt: | $(BLOBS)
	$(REGEN_TRAIN) $(REGEN_BEFORE_11) "$(firstword $|)#3d-1-047" --seed 0 --steps 3000 --stop-similarity 0.9999 --out $(@D)

$(REGEN)/%/eval.json: | $(REGEN)/%/model.pt
	$(SOFTREGEN) regrow $(firstword $|) --damage all --trials 8 --steps 200 --grow-steps 60 --stability-steps 1000 \
	  --locomotion --out $@

# --- evolutionary regeneration (paper section 4.1; Table 1, Fig. 5) -------------------------
# A second growth NCA evolved to regrow each differentiable-regeneration target after its left
# side is removed. Resumable: rerun the same command after an interruption. The paper ran
# population 1000 for 1000 generations; REGEN_EVO_GENERATIONS is what the cached runs got.
REGEN_EVO := data/regen_evolved
REGEN_EVO_GENERATIONS ?= 100
REGEN_EVOLVE = $(SOFTREGEN) regen-evolve --largest-component --population 1000 \
  --generations $(REGEN_EVO_GENERATIONS) --seed 0 --quiet --locomotion

$(REGEN_EVO)/legged-038/locomotion.json: | $(LEGGED)
	$(REGEN_EVOLVE) "$(firstword $|)#3d-legged-11-038" --out $(@D)
$(REGEN_EVO)/legged-025/locomotion.json: | $(LEGGED)
	$(REGEN_EVOLVE) "$(firstword $|)#3d-legged-11-025" --out $(@D)
$(REGEN_EVO)/walker-047/locomotion.json: | $(BLOBS)
	$(REGEN_EVOLVE) "$(firstword $|)#3d-1-047" --out $(@D)

# --- simulator fidelity (issue 3): softregen.sim against Voxelyze's own results for the four
# reference files; one run writes all four JSON files.
data/sim_fidelity/3d.json: | $(wildcard reference/voxelyze/*_calibration.json)
	$(PY) bench/sim_fidelity.py --out $(@D)

# --- the paper's experiment end to end (issue 13): evolved targets, regrown both ways --------
# Long: `make -f data.mk paper-pipeline` runs every step; data/MANIFEST.md estimates each. Not in
# DATA_TARGETS until run. Every step resumes: rerun the same command after an interruption.
# 1. Paper-scale 3D evolution (population 100, 300 generations, the voxel cost) with a fitness
#    chaos cannot fool: every body simulated once at dt_frac 0.9, the top 20 % re-simulated at
#    0.895 and 0.89 and selected on the median of the three (softregen.evolve.RESCORE_RULE).
#    Both networks, as the paper's targets came from both (Biped, Tripod ff; Multiped lstm); one
#    seed each, as a run takes 4-5 h on a slow 2-core machine (add seeds, ROBUST_SEEDS="0 1", if
#    the pick finds no three shapes among their candidates). A run stopped between sessions is
#    committed with its checkpoint and continues from it (data/MANIFEST.md says how far it got).
ROBUST_NETWORKS ?= ff lstm
ROBUST_SEEDS ?= 0
EVO_ROBUST := $(foreach n,$(ROBUST_NETWORKS),$(foreach s,$(ROBUST_SEEDS),$(EVO)/robust_3d_$(n)_p100_g300_s$(s)))
# The runs the targets are picked from (step 2), with their own seeds: see there.
TARGET_NETWORKS ?= ff
TARGET_SEEDS ?= 0 1
EVO_TARGETS := $(foreach n,$(TARGET_NETWORKS),$(foreach s,$(TARGET_SEEDS),$(EVO)/robust_3d_$(n)_p100_g300_s$(s)))

$(addsuffix /best_trajectory.npz,$(sort $(EVO_ROBUST) $(EVO_TARGETS))): $(EVO)/robust_%/best_trajectory.npz:
	$(SOFTREGEN) evolve --quiet --dim 3 --network $(word 2,$(subst _, ,$*)) --population 100 \
	  --generations 300 --seed $(call evo_field,$*,s) --fitness-rescore 0.2 --out $(@D)
	$(SOFTREGEN) grow $(@D) --out $(@D)/best.vxa --trajectory $@

# 2. The targets: the 50 best distinct bodies of each run and the 50 fittest others of its last
#    generation (the tripod and multiped were picked from 10 and 20 of seed 0's; widening them
#    there found no other eligible body, and costs a few minutes of simulation), simulated at
#    five time-step fractions; the best biped, tripod and multiped
#    (feet = patches of the lowest layer) of robust distance >= 20 that every cut bites
#    (softregen.targets). Writes <class>.vxa, <class>_genome.npz (the growth NCA that grew it)
#    and <class>.json for every class it can fill, and fails for a class it cannot (the
#    candidates' CSV either way): only that target's runs then wait for more candidates. A later
#    step starts once its own target's record exists (`target_ready`), without making the
#    pick's prerequisites: a step never starts an evolution run. Picking again keeps the
#    targets already picked (--keep, softregen.targets rule 6) and fills only the missing
#    classes, so a target's runs stay valid when a later seed adds candidates (to re-pick one,
#    remove its record and its run folders, which regen-evolve and train-regen would refuse to
#    mix with the new body).
#    The targets come from feed-forward runs (TARGET_NETWORKS, TARGET_SEEDS): seed 0's
#    candidates had walkers of 1, 3 and 4 feet above 20 voxel lengths by generation 123, while
#    the LSTM run's best was 13.3 at generation 50 with 250 generations (about 3 h here) to go,
#    and the steps after this one should not wait on it. Seed 0 alone gave no biped that every
#    cut bites (2 eligible of all its 106 distinct bests and last-generation bodies: a tripod
#    and a multiped; its late walkers are one-voxel-thick walls), so seed 1 adds candidates.
#    `paper-targets-now` makes the same pick from the runs as they stand, without finishing
#    them: a run still under way offers its best bodies so far and, for --final, the elites of
#    its last finished generation (its checkpoint); the records name the unfinished runs.
PAPER_TARGETS := biped tripod multiped
TARGETS_DIR := data/morphologies
PICK_TARGETS = $(SOFTREGEN) pick-targets $(EVO_TARGETS) --per-run 50 --final 50 --out $(TARGETS_DIR) --keep \
	  --candidates $(TARGETS_DIR)/targets_candidates.csv
.PHONY: paper-targets paper-targets-now
paper-targets: $(addsuffix /best_trajectory.npz,$(EVO_TARGETS))
	$(PICK_TARGETS)
paper-targets-now:
	$(PICK_TARGETS)
# $(call target_ready,<class>): fail with a one-line reason unless the target's record exists
target_ready = test -f $(TARGETS_DIR)/$(1).json || { echo "no $(1) target yet: make -f data.mk paper-targets (data/MANIFEST.md)" >&2; exit 1; }

# 3. Table 1, Fig. 5: regen-evolve at the paper's scale (population 1000, 1000 generations, left
#    cut) on each target, with both network types the paper compared. The damaged start is the
#    target's own growth with the left side emptied (alpha 0 there, growth's alphas elsewhere), as
#    the paper describes (--grown-by).
REGEN_EVO_PAPER := $(foreach t,$(PAPER_TARGETS),$(foreach n,ff lstm,$(REGEN_EVO)/$(t)_$(n)))
$(addsuffix /locomotion.json,$(REGEN_EVO_PAPER)): $(REGEN_EVO)/%/locomotion.json:
	@$(call target_ready,$(firstword $(subst _, ,$*)))
	$(SOFTREGEN) regen-evolve $(TARGETS_DIR)/$(firstword $(subst _, ,$*)).vxa --network $(lastword $(subst _, ,$*)) \
	  --grown-by $(TARGETS_DIR)/$(firstword $(subst _, ,$*))_genome.npz \
	  --population 1000 --generations 1000 --damage left --seed 0 --quiet --locomotion --out $(@D)

# 4. Tables 2-3, Figs. 6-8: train-regen with its defaults on each target, then
#    regrow --damage all --locomotion ($(REGEN)/%/eval.json above).
$(addprefix $(REGEN)/,$(addsuffix /model.pt,$(PAPER_TARGETS))): $(REGEN)/%/model.pt:
	@$(call target_ready,$*)
	$(REGEN_TRAIN) $(TARGETS_DIR)/$*.vxa --seed 0 --out $(@D)

# --- the paper's evolution statistics at its own number of runs (issue 25; Figs. 3b and 4b) -----
# One command per figure runs its whole campaign (softregen.campaign), two runs at a time, one
# core each:
#   SOFTREGEN_THREADS=1 OMP_NUM_THREADS=1 nice -n 19 make -f data.mk -j2 paper-fig3b paper-fig4b
# fig3b: 10 ff + 10 LSTM 2D runs of 300 x 500 (2d_<network>_p300_g500_s<seed>); fig4b: 24 + 24
# 3D runs of 100 x 300 with the voxel cost and the robust fitness
# (robust_3d_<network>_p100_g300_s<seed>). The runs still to do are read from the run folders'
# own records (`softregen campaign NAME --pending`), never from file times, so `make -n` on a
# fresh clone lists only them; each one resumes from its checkpoint, and a run another process
# is writing is refused (the folder's flock). CAMPAIGN_RUNS=N stops at seeds 0 .. N-1 of each network.
# On a Ray cluster: `softregen campaign fig4b --address ADDR` sends whole runs to it.
# `make -f data.mk paper-status` shows every run's generation, hours spent and left.
CAMPAIGN_RUNS ?=
campaign_pending = $(if $(wildcard $(SOFTREGEN)),$(shell $(SOFTREGEN) campaign $(1) --pending \
  $(if $(CAMPAIGN_RUNS),--runs-per-network $(CAMPAIGN_RUNS))),$(error $(SOFTREGEN) is missing: run `make venv` first))
.PHONY: paper-fig3b paper-fig4b
# (asked only when a campaign is among the goals: each ask starts the package)
paper-fig3b: $(addprefix campaign/fig3b/,$(if $(filter paper-fig3b,$(MAKECMDGOALS)),$(call campaign_pending,fig3b)))
paper-fig4b: $(addprefix campaign/fig4b/,$(if $(filter paper-fig4b,$(MAKECMDGOALS)),$(call campaign_pending,fig4b)))
campaign/%:
	$(SOFTREGEN) campaign $(firstword $(subst /, ,$*)) --only $(notdir $*) --quiet

.PHONY: paper-evolution paper-regen-evolve paper-regen paper-pipeline paper-status
paper-status:  # where each run stands, with the hours left at its rate so far
	@$(PY) -c "from softregen import paper; print(paper.pipeline_status().to_string(index=False))"
	@$(SOFTREGEN) campaign fig3b --status
	@$(SOFTREGEN) campaign fig4b --status
paper-evolution: $(addsuffix /best_trajectory.npz,$(EVO_ROBUST))
paper-regen-evolve: $(addsuffix /locomotion.json,$(REGEN_EVO_PAPER))
paper-regen: $(addprefix $(REGEN)/,$(addsuffix /eval.json,$(PAPER_TARGETS)))
paper-pipeline: paper-regen-evolve paper-regen

# --- the side-view world (issues 15 and 27; notebook fig_side_view_2d) --------------------------
# 2D growth NCAs evolved to walk standing in a vertical plane (softregen.sim2d, `evolve --world
# side`), feed forward and LSTM, SIDE_SEEDS seeds each, at SIDE_POPULATION x SIDE_GENERATIONS
# (the paper's 2D scale is 300 x 500; data/MANIFEST.md gives what the cached runs got), in the
# world of issue 27: self-collision, the largest piece only, and the step chosen by
# bench/side_view_convergence.py (SideConfig.dt_frac). Every body is simulated once and the
# top 20 % again at half the step, scored by the smaller distance (softregen.backends
# SIDE_ENSEMBLE_RATIO: a first run without it, in the world of issue 15, was won by a hopping
# block travelling by the integrator's error). Then the best feed-forward walker of seed 0, cut
# on the left, is regrown by an evolved regeneration NCA (regen-evolve on the 7x7 sheet,
# population 1000 as the paper's) and walked from the side.
# Folder names encode the run: sidev2_2d_<network>_p<population>_g<generations>_s<seed> (the
# runs of issue 15, side_2d_*, were made in the world before issue 27 and are kept as they were).
# `make -f data.mk side-view-evolution` runs them one after another (seed 0 ff, seed 0 LSTM,
# seed 1 ff, ...), each resumed from its checkpoint.npz if it was stopped (SIGTERM stops a run
# cleanly at the end of a generation), and skips the finished ones.
# The default step costs about 8x the step of issue 15 per body (bench/side_view_convergence.py):
# 20 x 16 per run, ten runs, is about 4 h of one core.
SIDE_POPULATION ?= 20
SIDE_GENERATIONS ?= 16
SIDE_SEEDS ?= 0 1 2 3 4
SIDE_REGEN_GENERATIONS ?= 300
SIDE_RUNS := $(foreach s,$(SIDE_SEEDS),$(foreach n,ff lstm,$(EVO)/sidev2_2d_$(n)_p$(SIDE_POPULATION)_g$(SIDE_GENERATIONS)_s$(s)))
SIDE_REGEN := $(REGEN_EVO)/sidev2_2d_ff_p$(SIDE_POPULATION)_g$(SIDE_GENERATIONS)_s0_ff
.PHONY: side-view side-view-evolution
side-view: side-view-evolution $(SIDE_REGEN)/locomotion.json
side-view-evolution: $(addsuffix /best.vxa,$(SIDE_RUNS))

# $(call side_evolve,STEPS): a side-view run whose top 20 % is scored by the smallest distance
# over STEPS steps (dt, dt/2, ...), then its best body grown
side_evolve = $(SOFTREGEN) evolve --quiet --dim 2 --world side --network $(word 2,$(subst _, ,$*)) \
	  --population $(call evo_field,$*,p) --generations $(call evo_field,$*,g) --seed $(call evo_field,$*,s) \
	  --fitness-ensemble $(1) --fitness-reduce min --fitness-rescore 0.2 --out $(@D) && \
	$(SOFTREGEN) grow $(@D) --out $@
$(EVO)/sidev2_%/best.vxa:
	$(call side_evolve,2)

# The same comparison scored over three steps (issue 27, session 14): the top 20 % again at dt/2
# and dt/4, scored by the smallest of the three distances. The ladder above lets chaotic walkers
# through: bench/side_view_convergence.py finds best walkers of the sidev2 runs that a 1 % change
# of step moves by 10-100 %, lucky at both dt and dt/2 (README, the side-view world). Each body of
# the top costs 7 runs at dt instead of 3 (about 1.6x a run's time). Folders
# sider3_2d_<network>_p<population>_g<generations>_s<seed>; `make -f data.mk side-view-robust`.
SIDE3_RUNS := $(foreach s,$(SIDE_SEEDS),$(foreach n,ff lstm,$(EVO)/sider3_2d_$(n)_p$(SIDE_POPULATION)_g$(SIDE_GENERATIONS)_s$(s)))
# The regrowth panel on this ladder's walkers too: the runs of SIDE3_REGEN_SEEDS, ff seeds with
# the ladder's best walkers (seed 0's, 27.54 voxel lengths and 28.1-25.9 from dt to dt/8, the best
# when two seeds were done; seed 3's, 28.68, the best of four; see MANIFEST).
# `make -f data.mk side-view-robust-regen`.
SIDE3_REGEN_SEEDS ?= 0 3
SIDE3_REGEN := $(foreach s,$(SIDE3_REGEN_SEEDS),$(REGEN_EVO)/sider3_2d_ff_p$(SIDE_POPULATION)_g$(SIDE_GENERATIONS)_s$(s)_ff)
.PHONY: side-view-robust side-view-robust-regen
side-view-robust: $(addsuffix /best.vxa,$(SIDE3_RUNS))
side-view-robust-regen: $(addsuffix /locomotion.json,$(SIDE3_REGEN))
$(EVO)/sider3_%/best.vxa:
	$(call side_evolve,3)

# $(call side_regen,LADDER): regen-evolve on the best walker of the run LADDER_$*, cut on the left
side_regen = $(SOFTREGEN) regen-evolve $(firstword $|) --grown-by $(EVO)/$(1)_$*/best_genome.npz --network ff \
	  --population 1000 --generations $(SIDE_REGEN_GENERATIONS) --damage left --seed 0 --world side --quiet --locomotion \
	  --out $(@D)
$(REGEN_EVO)/sidev2_%_ff/locomotion.json: | $(EVO)/sidev2_%/best.vxa
	$(call side_regen,sidev2)
$(REGEN_EVO)/sider3_%_ff/locomotion.json: | $(EVO)/sider3_%/best.vxa
	$(call side_regen,sider3)

# --- regrowth while walking (issue 29; notebook fig_regrowth_while_walking) ----------------------
# Each target grown by its differentiable NCA walks at the paper's 3D settings; at 0.3 s (10
# cycles after settling) one of the six cuts strikes, and the NCA regrows the body while it
# walks, one NCA step per quarter actuation cycle for 1.25 s (200 steps, the paper's regrowth).
# The six cuts walk side by side in one simulation; the GIF shows the left cut. The fast/ walks
# regrow four times as fast (16 NCA steps a cycle; 200 steps in 0.5 s): does a body that heals
# before it falls keep walking?
WALK_REGROW := data/walk_regrow
WALK_CUTS := left right top bottom front back
.PHONY: walk-regrow
walk-regrow: $(foreach t,$(PAPER_TARGETS),$(WALK_REGROW)/$(t).json $(WALK_REGROW)/fast/$(t).json)
# $(call walk,EXTRA OPTIONS): the six cuts of one target's walk, written to $@ only if it succeeds
walk = mkdir -p $(@D) && $(SOFTREGEN) walk-regrow $(firstword $|) $(foreach c,$(WALK_CUTS),--damage $(c)) --at 0.3 \
  --seed 0 $(1) --json > $@.tmp && mv $@.tmp $@ || { rm -f $@.tmp; exit 1; }
$(foreach t,$(PAPER_TARGETS),$(WALK_REGROW)/fast/$(t).json): $(WALK_REGROW)/fast/%.json: | $(REGEN)/%/model.pt
	$(call walk,--nca-per-cycle 16 --regrow-time 0.5)
$(foreach t,$(PAPER_TARGETS),$(WALK_REGROW)/$(t).json): $(WALK_REGROW)/%.json: | $(REGEN)/%/model.pt
	$(call walk,$(if $(filter $(firstword $(PAPER_TARGETS)),$*),--gif $(@D)/$*_left.gif))

# --- damage sweeps (issue 28; notebook fig_damage_sweeps) --------------------------------------
# Regrowth and walking against the share of the body removed (random, chunk, sphere; 0.1-0.9,
# 20 trials per point, the first 5 simulated) and under 10 rounds of sphere damage, for each
# target by both methods: the differentiable NCA (data/regen/<t>/model.pt) and the evolved
# feed-forward regeneration NCA (data/regen_evolved/<t>_ff, trained for the left cut only).
# Resumable: rerun the same command after an interruption. Run one target at a time.
DAMAGE_SWEEP := data/damage_sweep
$(foreach t,$(PAPER_TARGETS),$(DAMAGE_SWEEP)/$(t)/summary.json): $(DAMAGE_SWEEP)/%/summary.json: \
  $(REGEN)/%/eval.json $(REGEN_EVO)/%_ff/locomotion.json
	$(SOFTREGEN) sweep-damage $(REGEN)/$*/model.pt --evolved $(REGEN_EVO)/$*_ff \
	  --grown-by $(TARGETS_DIR)/$*_genome.npz --seed 0 --quiet --out $(@D)
.PHONY: damage-sweeps
damage-sweeps: $(foreach t,$(PAPER_TARGETS),$(DAMAGE_SWEEP)/$(t)/summary.json)
