# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Evolutionary regeneration: similarity and locomotion (paper Table 1)
#
# A second growth NCA, evolved by the GA, regrows each body after its left side is removed
# (paper section 4.1). Similarity is the number of matching cells of the 9x9x9 growth grid
# (out of 729); locomotion is the distance (voxel lengths, `SimConfig.paper_3d()`) of the
# original, the damaged and the regrown body, with the last two also as a fraction of the
# original. Cached runs: `data/regen_evolved/<body>/` from `softregen regen-evolve ...
# --locomotion` (see `data/MANIFEST.md` for their scale). At `SCALE=tiny` a toy run is evolved
# in seconds and simulated briefly.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import json

import numpy as np
import pandas as pd

from softregen import cli, regen_evolve

BODIES = ("walker-047", "legged-025", "legged-038")  # the differentiable-regeneration targets too

if SCALE == "tiny":
    folder = paper.scratch_dir("regen_evolved_tiny") / "toy"
    cli.main(["regen-evolve", "data/morphologies/walker.vxa", "--tiny", "--quiet", "--locomotion",
              "--out", str(folder)])
    runs = {"toy": folder}
else:
    runs = {b: paper.data_dir() / "regen_evolved" / b for b in BODIES}

rows = []
for name, d in runs.items():
    rebuild = f"make -f data.mk data/regen_evolved/{name}/locomotion.json"
    paper.require(d / "result.npz", rebuild)
    res = regen_evolve.load_result(d)
    loc = paper.read_json(d / "locomotion.json", rebuild)
    cfg = res["config"]["config"]
    rows.append({
        "body": name, "network": cfg["network"],
        "similarity %": 100 * float(res["best_matches"]) / int(res["grid_cells"]),
        "matched cells": f"{int(res['best_matches'])}/{int(res['grid_cells'])}",
        "original": loc["original"], "damaged": loc["damaged"],
        "damaged %": 100 * loc["damaged_ratio"], "regrown": loc["regrown"],
        "regrown %": 100 * loc["regrown_ratio"],
        "population x generations": f"{cfg['population']} x {cfg['generations']}",
    })
table = pd.DataFrame(rows)
paper.save_table(table, "table_evolved_regeneration", floatfmt=".3g")
table
