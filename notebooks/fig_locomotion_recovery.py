# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Recovery of locomotion, evolution against differentiable programming (paper Fig. 9)
#
# After the left cut (the three columns x < 3 removed), each target body is regrown twice: by
# the second growth NCA that evolution found (section 4.1, `data/regen_evolved/<body>/`) and by
# the NCA trained with gradients (section 4.2, `data/regen/<body>/`: the body of the cached
# evaluation's first trial after the left cut and 200 regrowth steps, the body whose distance
# Table 2 reports). For each target: the original, the damaged, the evolution-regrown and the
# differentiable-regrown body, and a side view (x-z) of each at five moments after the settle
# time (lightest first; frames shifted right by the body's width plus three voxels on top of
# the real displacement), simulated here at `SimConfig.paper_3d()` with the full settle, as the
# cached distances were (about a minute for twelve bodies on a busy 2-core machine). The paper
# claims that for all three robots the differentiable-regrown body travels further than the
# evolution-regrown one (section 4.2.3).
#
# The targets are those `softregen.paper.regen_targets` matches to the paper's Biped, Tripod and
# Multiped (the evolved targets of `data/morphologies/{biped,tripod,multiped}.json` once both of
# their runs are cached, until then the Voxelyze reference bodies by position only). At
# `SCALE=tiny` the toy runs of the other regeneration notebooks are simulated for 0.03 s.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from softregen import paper_values, render

regen = paper.load_regen(SCALE)
evolved = paper.load_evolved_regen(SCALE)
# A target needs both kinds of run, of the same body (the toys of SCALE=tiny: the same paper target).
pairs = paper.regen_pairs(regen, evolved, by_paper=SCALE == "tiny")
if not pairs:
    raise paper.CacheError("no target has both an evolutionary (data/regen_evolved/) and a differentiable "
                           "(data/regen/) regeneration run; rebuild them with: make -f data.mk data")
pd.DataFrame([{"body": n, "paper target": ev.paper or "", "differentiable run": d.name,
               "voxels": int((ev.target > 0).sum())} for n, ev, d in pairs])

# %%
KINDS = ("original", "damaged (left cut)", "evolution-regrown", "differentiable-regrown")
bodies = []
for name, ev, diff in pairs:
    bodies += [ev.target, ev.damaged, ev.regrown, diff.body("left", "regrown")]
sim = dict(sim_time=0.03, settle_time=0.01, record_every=50) if SCALE == "tiny" else {}
trajectories = paper.simulate_trajectories(bodies, **sim)
runs = {name: dict(zip(KINDS, trajectories[4 * i:4 * i + 4])) for i, (name, _, _) in enumerate(pairs)}

# %%
fig = plt.figure(figsize=(15, 4.6 * len(pairs)))
grid = fig.add_gridspec(2 * len(pairs), len(KINDS), height_ratios=[1.3, 1] * len(pairs))
for row, (name, ev, diff) in enumerate(pairs):
    tr = runs[name]
    d0 = tr["original"].distance
    for col, kind in enumerate(KINDS):
        t = tr[kind]
        ax = fig.add_subplot(grid[2 * row, col], projection="3d")
        share = f" ({100 * t.distance / d0:.0f} %)" if d0 > 0 and col else ""
        stands = f" = paper's {ev.paper}" if ev.paper and not col else ""
        render.voxels(ax, t.morphology, title=f"{name}{stands}\n{kind}: {t.distance:.2f}{share}" if not col
                      else f"{kind}\n{t.distance:.2f} voxel lengths{share}")
        ax = fig.add_subplot(grid[2 * row + 1, col])
        t.draw(ax, view="side", size=5)
fig.tight_layout()
paper.save_figure(fig, "fig9_locomotion_recovery")

# %% [markdown]
# ## The distances beside the paper's
# Distances in voxel lengths, and as a percentage of the original's. The paper's values
# ("(paper)" columns): original, damaged and evolution-regrown from its Table 1, the
# differentiable-regrown share from its Table 2 (left cut). "cached" says whether the distances
# simulated here equal those of the cached records (`locomotion.json`, `eval.json`).

# %%
rows = []
for name, ev, diff in pairs:
    tr, p = runs[name], ev.paper
    d = {k: t.distance for k, t in tr.items()}
    pct = lambda k: 100 * d[k] / d["original"] if d["original"] > 0 else np.nan  # noqa: E731
    t1 = lambda q: paper_values.value("table1", p, q, np.nan)  # noqa: E731
    row = {"body": name, "paper target": p or "",
           "original": d["original"], "original (paper)": t1("original distance"),
           "damaged %": pct("damaged (left cut)"), "damaged % (paper)": 100 * t1("damaged"),
           "evolution-regrown %": pct("evolution-regrown"), "evolution-regrown % (paper)": 100 * t1("regrown"),
           "differentiable-regrown %": pct("differentiable-regrown"),
           "differentiable-regrown % (paper)": 100 * paper_values.value("table2", p, "left regrown", np.nan),
           "differentiable further": d["differentiable-regrown"] > d["evolution-regrown"],
           "differentiable further (paper)": "yes" if p else ""}
    if SCALE == "cached":
        loc, dloc = ev.locomotion, diff.locomotion
        cached = [loc["original"], loc["damaged"], loc["regrown"], dloc["left"]["regrown"] if dloc else np.nan]
        row["cached"] = bool(np.allclose([d[k] for k in KINDS], cached, rtol=1e-6, atol=1e-9))
    rows.append(row)
table = pd.DataFrame(rows)
paper.save_table(table, "fig9_locomotion_recovery", floatfmt=".3g")
table
