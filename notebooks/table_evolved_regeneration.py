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
#
# Each of our cells sits beside the paper's ("(paper)" columns, from `softregen.paper_values`,
# Table 1 of the paper). Our bodies stand for the paper's Biped, Tripod and Multiped as
# `softregen.paper.regen_targets` matches them: the evolved targets of
# `data/morphologies/{biped,tripod,multiped}.json` once their runs are cached, until then the
# Voxelyze reference bodies walker-047, legged-025 and legged-038, by position only (their
# shapes are not the paper's). Bodies that stand for no paper target are extra rows with empty
# paper cells.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import numpy as np
import pandas as pd

from softregen import paper_values

NETWORKS = {"ff": "feed forward", "lstm": "recurrent"}
runs = paper.load_evolved_regen(SCALE)

rows = []
for name, r in runs.items():
    loc, cfg = r.locomotion, r.config
    pv = lambda q: paper_values.value("table1", r.paper, q, np.nan)  # noqa: E731
    rows.append({
        "body": name, "paper target": r.paper or "",
        "network": NETWORKS[cfg.network], "network (paper)": pv("network") if r.paper else "",
        "similarity %": 100 * r.similarity, "similarity % (paper)": 100 * pv("similarity"),
        "matched cells": f"{r.matches}/{r.grid_cells}",
        "matched (paper)": f"{pv('matched cells'):.0f}/729" if r.paper else "",
        "original": loc["original"], "original (paper)": pv("original distance"),
        "damaged": loc["damaged"], "damaged (paper)": pv("damaged distance"),
        "damaged %": 100 * loc["damaged_ratio"], "damaged % (paper)": 100 * pv("damaged"),
        "regrown": loc["regrown"], "regrown (paper)": pv("regrown distance"),
        "regrown %": 100 * loc["regrown_ratio"], "regrown % (paper)": 100 * pv("regrown"),
        "population x generations": f"{cfg.population} x {len(r.generations)}",
        "population x generations (paper)": "1000 x 1000",
    })
table = pd.DataFrame(rows)
paper.save_table(table, "table_evolved_regeneration", floatfmt=".3g")
table

# %% [markdown]
# ## Both network types, target by target
#
# The paper trained feed-forward and recurrent regeneration NCAs for every target and reports
# the better one (section 4.1.2: Biped and Tripod feed forward, Multiped recurrent, "consistent
# with the original network type for locomotion"). The table above does the same; this one
# lists every run, so that the other network's result is not lost. A run still under way (or
# stopped between sessions) shows its best so far and the generations its checkpoint holds.

# %%
every = paper.load_evolved_regen(SCALE, every_network=True)
shown = set(runs)
rows = []
for name, r in every.items():
    cfg, hist = r.config, r.history
    loc = r.locomotion if r.finished and (r.path / "locomotion.json").exists() else {}
    best = float(hist["best"].max()) if len(hist) else np.nan  # matched cells, best so far
    rows.append({
        "target": paper.target_of(name), "paper target": r.paper or "", "network": NETWORKS[cfg.network],
        "state": "complete" if r.finished else "unfinished" if len(hist) else "started",
        "generations": f"{len(hist)}/{cfg.generations}",
        "best matched cells": best,
        "similarity %": 100 * float(hist["best_similarity"].max()) if len(hist) else np.nan,
        "regrown %": 100 * loc["regrown_ratio"] if loc else np.nan,
        "in Table 1": "yes" if name in shown and r.finished else "",
        "paper's better network": paper_values.value("table1", r.paper, "network", "") if r.paper else "",
    })
networks_table = pd.DataFrame(rows)  # the targets in Table 1's order, feed forward first
paper.save_table(networks_table, "table_evolved_regeneration_networks", floatfmt=".3g")
networks_table
