# Recipes that recompute the cached results in data/ (slow). Run with `make data`, or one
# result with `make -f data.mk data/<path>`. data/MANIFEST.md lists each result with its scale
# and wall time. Add a target per result and list it in DATA_TARGETS.

VENV := .venv
SOFTREGEN := $(VENV)/bin/softregen
PY := $(VENV)/bin/python

DATA_TARGETS := data/morphologies/walker.vxa

.PHONY: all
all: $(DATA_TARGETS)

# The best-moving body of Voxelyze's 3D reference set, as a .vxa for pictures and VoxCad.
data/morphologies/walker.vxa: reference/voxelyze/voxelyze_3d_calibration.json
	mkdir -p $(@D)
	$(SOFTREGEN) convert "$<#3d-1-047" $@
