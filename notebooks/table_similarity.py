# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Similarity of the regrown bodies to the originals (paper Table 3)
#
# Similarity = fraction of the grid's cells whose type (argmax of the NCA's type logits)
# equals the target's, empty cells included. Per body: growth from the seed (60 steps),
# each of the six cuts followed by 200 regrowth steps, and stability (1000 steps from the
# seed). Each entry is the mean over the cached evaluation's stochastic trials with a 95 %
# percentile-bootstrap interval (`softregen.metrics.bootstrap_ci`). "all-empty grid" is the
# similarity of a grid with no body at all (the target's share of empty cells).

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import numpy as np
import pandas as pd

from softregen import damage, metrics

runs = paper.regen_runs(SCALE)
evals = paper.read_regen(runs, "eval.json")
models = paper.read_regen(runs, "model.pt")


def cell(values):
    est, lo, hi = metrics.bootstrap_ci(values, seed=0)
    return f"{100 * est:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


rows, numbers = [], []
for name, ev in evals.items():
    target = models[name][1]["target"]
    # An NCA that grows nothing still scores the share of empty cells: the floor of this table.
    row = {"body": name, "trials": ev["trials"], "all-empty grid": f"{100 * float((target == 0).mean()):.1f}",
           "growth": cell(ev["growth"]["final"])}
    num = {"body": name, "growth": float(np.mean(ev["growth"]["final"]))}
    for cut in damage.CUTS:
        row[cut] = cell(ev["damage"][cut]["final"])
        num[cut] = float(np.mean(ev["damage"][cut]["final"]))
    cut_means = [num[c] for c in damage.CUTS]
    row["mean of cuts"] = f"{100 * np.mean(cut_means):.1f}"
    row["worst cut"] = f"{100 * np.min(cut_means):.1f}"
    if "stability" in ev:
        row[f"stability ({ev['stability']['steps']})"] = cell(ev["stability"]["final"])
    rows.append(row)
    numbers.append(num)
table = pd.DataFrame(rows)
paper.save_table(table, "table_similarity")
table

# %%
after = pd.DataFrame([{"body": n, **{c: 100 * float(np.mean(ev["damage"][c]["after_damage"])) for c in damage.CUTS}}
                      for n, ev in evals.items()])
print("similarity (%) right after each cut, before regrowth:")
after.round(1)
