# softregen paper package.
#   make          regenerate every figure and table from the cached results in data/
#   make test     run the whole test suite (every notebook included, at SCALE=tiny)
#   make lab      open the notebooks in JupyterLab (installs the `lab` extra into .venv)
# Results (slow, `make data`) and figures (fast, `make`) are separate; `make clean` never
# touches data/.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
LIB := $(wildcard softregen/*.py softregen/*/*.py)

# The side-view figure (beyond the paper) is built once its runs are cached (make -f data.mk
# side-view); until then only the tests run it, at SCALE=tiny.
SIDE_VIEW_CACHED := $(wildcard data/evolution/sidev2_2d_*/generations.csv)
FIG_NOTEBOOKS := $(sort $(filter-out $(if $(SIDE_VIEW_CACHED),,notebooks/fig_side_view_2d.py),$(wildcard notebooks/fig*.py)))
TABLE_NOTEBOOKS := $(sort $(wildcard notebooks/table*.py))
nb_out = $(patsubst notebooks/%.py,build/notebooks/%.ipynb,$(1))

.PHONY: all venv figures tables pages lab lab-setup browser test data bench clean
# A notebook that fails leaves no .ipynb behind, so the next `make` reruns it (and writes no page of its traceback).
.DELETE_ON_ERROR:
.DEFAULT_GOAL := all

all: figures tables pages

venv: $(STAMP)

# torch==2.13.0 is the CPU build (a plain `torch` would pull a multi-GB CUDA build). The ray
# extra is installed too, so that the test comparing Ray and local evaluation runs.
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,ray]"
	touch $@

figures: $(call nb_out,$(FIG_NOTEBOOKS))
tables: $(call nb_out,$(TABLE_NOTEBOOKS))

# A notebook reruns when it, the library, or the cached data it reads change. Notebook-specific
# data dependencies are listed below the rule.
build/notebooks/%.ipynb: notebooks/%.py $(LIB) tools/run_notebook.py $(STAMP)
	$(PY) tools/run_notebook.py $< --out $@

# Each executed notebook as a page to read, build/notebooks/<name>.html (outputs and figures
# embedded), and their index in the order of the paper, build/notebooks/index.html. One process
# writes the pages older than their notebook or than tools/pages*, as make would decide, and
# does nothing else when none is (a process per page would import nbconvert each time).
pages: $(call nb_out,$(FIG_NOTEBOOKS) $(TABLE_NOTEBOOKS))
	$(PY) tools/pages.py build $^ --index build/notebooks/index.html

# --- data each notebook reads (add a line per notebook) ----------------------------------
build/notebooks/fig_cell_types.ipynb: data/morphologies/walker.vxa
# Which bodies stand for the paper's Biped, Tripod and Multiped (softregen.paper.regen_targets).
TARGETS_JSON := $(wildcard data/morphologies/biped.json data/morphologies/tripod.json data/morphologies/multiped.json)
REGEN_EVOLVED := $(wildcard data/regen_evolved/*/result.npz) $(TARGETS_JSON)
DAMAGE_SWEEPS := $(wildcard data/damage_sweep/*/summary.json data/damage_sweep/*/trials.csv data/damage_sweep/*/repeat.csv \
  data/damage_sweep/*/examples.json)
build/notebooks/fig_evolved_regeneration.ipynb: $(REGEN_EVOLVED) $(wildcard data/regen_evolved/*/checkpoint.npz)
build/notebooks/table_evolved_regeneration.ipynb: $(REGEN_EVOLVED) $(wildcard data/regen_evolved/*/locomotion.json data/regen_evolved/*/checkpoint.npz)
build/notebooks/fig_locomotion_recovery.ipynb: $(REGEN_EVOLVED) $(wildcard data/regen_evolved/*/locomotion.json data/regen/*/eval.json)
build/notebooks/table_paper_comparison.ipynb: $(REGEN_EVOLVED) $(wildcard data/evolution/*/generations.csv \
  data/evolution/*/provenance.json data/regen_evolved/*/locomotion.json data/regen_evolved/*/provenance.json \
  data/regen/*/summary.json data/regen/*/eval.json) $(DAMAGE_SWEEPS)
build/notebooks/fig_evolution_2d.ipynb: $(wildcard data/evolution/2d_*/generations.csv data/evolution/demo_2d_*/generations.csv \
  data/evolution/2d_*/best_trajectory.npz data/evolution/demo_2d_*/best_trajectory.npz)
build/notebooks/fig_evolution_3d.ipynb: $(wildcard data/evolution/3d_*/generations.csv data/evolution/3d_*/best_trajectory.npz \
  data/evolution/robust_3d_*/generations.csv data/evolution/robust_3d_*/best_trajectory.npz)
build/notebooks/fig_targets.ipynb: $(TARGETS_JSON) $(wildcard data/morphologies/targets_candidates.csv data/regen/*/config.json \
  data/evolution/robust_*/generations.csv)
build/notebooks/fig_training_curves.ipynb: $(wildcard data/regen/*/loss.csv data/regen/*/summary.json) $(TARGETS_JSON)
build/notebooks/fig_growth_nca.ipynb: $(wildcard data/regen/*/eval.json data/regen/*/model.pt) $(TARGETS_JSON)
build/notebooks/fig_damage_sweeps.ipynb: $(DAMAGE_SWEEPS) $(TARGETS_JSON)
build/notebooks/fig_regrowth_while_walking.ipynb: $(wildcard data/walk_regrow/*.json data/walk_regrow/fast/*.json data/walk_regrow/*.gif) $(TARGETS_JSON)
build/notebooks/fig_regeneration.ipynb: $(wildcard data/regen/*/eval.json data/regen/*/model.pt) $(TARGETS_JSON)
build/notebooks/table_similarity.ipynb: $(wildcard data/regen/*/eval.json) $(TARGETS_JSON)
build/notebooks/table_locomotion_recovery.ipynb: $(wildcard data/regen/*/eval.json) $(TARGETS_JSON)
build/notebooks/fig_sim_fidelity.ipynb: $(wildcard data/sim_fidelity/*.json)
build/notebooks/fig_side_view_2d.ipynb: $(wildcard data/evolution/side[vr][23]_2d_*/generations.csv data/evolution/side[vr][23]_2d_*/best_genome.npz \
  data/regen_evolved/side[vr][23]_*/locomotion.json data/regen_evolved/side[vr][23]_*/result.npz)
build/notebooks/fig_animations.ipynb: $(wildcard data/evolution/2d_ff_p300_g500_s0/best_trajectory.npz \
  data/evolution/3d_ff_p100_g300_s0/best_trajectory.npz data/regen/*/model.pt data/regen/*/config.json)

test: $(STAMP)
	$(PY) -m pytest

# Chromium (Debian's package; needs root) for tests/test_view.py, which opens `softregen view`'s
# HTML in a headless browser and checks the screenshots; without it that test is skipped.
browser:
	apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium

# --- JupyterLab on the repository: notebooks/*.py open as notebooks (jupytext) ---------------
# lab-setup adds the `lab` extra to .venv, registers the .venv kernel as "softregen" (the
# default kernel), and makes JupyterLab open .py files as notebooks (tools/lab/). Saving a
# notebook writes its .py alone (jupytext.toml). `make lab LAB_ARGS="--port 8899 --no-browser"`
# passes options on.
LAB_STAMP := $(VENV)/.lab-stamp
LAB_ARGS ?=
lab-setup: $(LAB_STAMP)
$(LAB_STAMP): $(STAMP) tools/lab/overrides.json tools/lab/jupyter_server_config.json
	$(PY) -m pip install --quiet -e ".[test,ray,lab]"
	$(PY) -m ipykernel install --sys-prefix --name softregen --display-name "Python 3 (softregen .venv)"
	install -D -m 644 tools/lab/overrides.json $(VENV)/share/jupyter/lab/settings/overrides.d/softregen.json
	install -D -m 644 tools/lab/jupyter_server_config.json $(VENV)/etc/jupyter/jupyter_server_config.json
	touch $@

lab: $(LAB_STAMP)
	$(VENV)/bin/jupyter lab --notebook-dir=. --ServerApp.default_url=/lab/tree/notebooks \
		$(if $(filter 0,$(shell id -u)),--allow-root) $(LAB_ARGS)

# --- slow: recompute the cached results in data/ --------------------------------------------
# The recipes live in data.mk (add yours there, to its DATA_TARGETS), so that `make` never
# recomputes data just because a fresh clone gave files arbitrary timestamps.
data: $(STAMP)
	$(MAKE) -f data.mk

# A cached result a notebook needs but that is missing: say how to rebuild it.
data/%:
	@echo "missing cached result $@: rebuild it with 'make -f data.mk $@' (or 'make data')" >&2; exit 1

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build .pytest_cache .hypothesis
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -print | xargs rm -rf
