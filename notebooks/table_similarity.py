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
#
# Beside each cut, the paper's value for the target the body stands for ("(paper)" columns:
# Table 3 of the paper; its growth column: section 4.2.2 says every grown body matched exactly).
# The matching of our bodies to the paper's Biped, Tripod and Multiped is
# `softregen.paper.regen_targets`: the evolved targets of
# `data/morphologies/{biped,tripod,multiped}.json` once their runs are cached, until then the
# reference bodies walker-047, legged-025, legged-038 by position only. The paper regrew the
# Tripod for 150 steps, the others for 200; ours all ran the evaluation's `regrow_steps`.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import numpy as np
import pandas as pd

from softregen import damage, metrics, paper_values

runs = paper.load_regen(SCALE)


def cell(values):
    est, lo, hi = metrics.bootstrap_ci(values, seed=0)
    return f"{100 * est:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def paper_cell(target, quantity, topic="table3"):
    v = paper_values.value(topic, target, quantity)
    return "" if v is None else f"{100 * v:g}"


rows = []
for name, r in runs.items():
    ev = r.eval
    # An NCA that grows nothing still scores the share of empty cells: the floor of this table.
    row = {"body": name, "paper target": r.paper or "", "trials": ev["trials"],
           "regrowth steps": ev["regrow_steps"],
           "all-empty grid": f"{100 * float((r.target == 0).mean()):.1f}",
           "growth": cell(ev["growth"]["final"]), "growth (paper)": paper_cell("" if r.paper else None,
                                                                                 "growth similarity", "regrow")}
    cut_means = []
    for cut in damage.CUTS:
        row[cut] = cell(ev["damage"][cut]["final"])
        row[f"{cut} (paper)"] = paper_cell(r.paper, cut)
        cut_means.append(float(np.mean(ev["damage"][cut]["final"])))
    row["mean of cuts"] = f"{100 * np.mean(cut_means):.1f}"
    row["worst cut"] = f"{100 * np.min(cut_means):.1f}"
    if r.paper:
        row["worst cut (paper)"] = f"{100 * min(paper_values.value('table3', r.paper, c) for c in damage.CUTS):g}"
    if "stability" in ev:
        row[f"stability ({ev['stability']['steps']})"] = cell(ev["stability"]["final"])
    rows.append(row)
table = pd.DataFrame(rows).fillna("")
paper.save_table(table, "table_similarity")
table

# %%
after = pd.DataFrame([{"body": n, **{c: 100 * float(np.mean(r.eval["damage"][c]["after_damage"])) for c in damage.CUTS}}
                      for n, r in runs.items()])
print("similarity (%) right after each cut, before regrowth:")
after.round(1)
