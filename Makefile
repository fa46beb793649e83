# softregen paper package.
#   make          regenerate every figure and table from the cached results in data/
#   make test     run the whole test suite (every notebook included, at SCALE=tiny)
# Results (slow, `make data`) and figures (fast, `make`) are separate; `make clean` never
# touches data/.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
LIB := $(wildcard softregen/*.py softregen/*/*.py)

FIG_NOTEBOOKS := $(sort $(wildcard notebooks/fig*.py))
TABLE_NOTEBOOKS := $(sort $(wildcard notebooks/table*.py))
nb_out = $(patsubst notebooks/%.py,build/notebooks/%.ipynb,$(1))

.PHONY: all venv figures tables test data bench clean
.DEFAULT_GOAL := all

all: figures tables

venv: $(STAMP)

# torch==2.13.0 is the CPU build (a plain `torch` would pull a multi-GB CUDA build).
$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test]"
	touch $@

figures: $(call nb_out,$(FIG_NOTEBOOKS))
tables: $(call nb_out,$(TABLE_NOTEBOOKS))

# A notebook reruns when it, the library, or the cached data it reads change. Notebook-specific
# data dependencies are listed below the rule.
build/notebooks/%.ipynb: notebooks/%.py $(LIB) tools/run_notebook.py $(STAMP)
	$(PY) tools/run_notebook.py $< --out $@

# --- data each notebook reads (add a line per notebook) ----------------------------------
build/notebooks/fig_cell_types.ipynb: data/morphologies/walker.vxa

test: $(STAMP)
	$(PY) -m pytest

# --- slow: recompute the cached results in data/ (see data/MANIFEST.md) ------------------
DATA_TARGETS := data/morphologies/walker.vxa
data: $(STAMP) $(DATA_TARGETS)

# The best-moving body of Voxelyze's 3D reference set, as a .vxa for pictures and VoxCad.
data/morphologies/walker.vxa: reference/voxelyze/voxelyze_3d_calibration.json | $(STAMP)
	mkdir -p $(@D)
	$(VENV)/bin/softregen convert "$<#3d-1-047" $@

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf build .pytest_cache .hypothesis
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -print | xargs rm -rf
