# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The simulator against Voxelyze
#
# `softregen.sim` re-implements the Voxelyze build the paper ran. Here its travel distances
# for the reference robots of `reference/voxelyze/` (random 3D bodies, 3D legged bodies, 2D
# sheets and 2D legged sheets, all at the paper's settings) against Voxelyze's own
# `NormFinalDist` for the same bodies. The figures of merit: Spearman rank correlation over
# each file (target >= 0.9) and the median relative error over the better-moving half of
# each file (target <= 15 %). The cached comparison is `data/sim_fidelity/*.json`, written
# by `python bench/sim_fidelity.py --out data/sim_fidelity`.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from softregen.sim import reference

LABELS = {"3d": "3D", "3d_legged": "3D legged", "2d": "2D", "2d_legged": "2D legged"}

# %% [markdown]
# At cached scale the comparison is read from `data/sim_fidelity/`; at tiny scale the first
# three robots of two files are simulated for 0.06 s only (so the numbers mean nothing, but
# every step of the pipeline runs).

# %%
if SCALE == "tiny":
    runs = {name: reference.compare(name, limit=3, sim_time=0.06, settle_time=0.01)
            for name in ("3d_legged", "2d_legged")}
else:
    rebuild = "python bench/sim_fidelity.py --out data/sim_fidelity"
    runs = {name: paper.read_json(paper.data_dir() / "sim_fidelity" / f"{name}.json", rebuild)
            for name in reference.FILES}

table = pd.DataFrame([{"robots": r["file"], "n": r["robots"], "Spearman rho": r["spearman"],
                       "median rel. error (top half)": r["median_rel_err"], "diverged": r["diverged"],
                       "softregen s": r["wall_s"], "Voxelyze s (1 core)": r["voxelyze_wall_s"]}
                      for r in runs.values()])
table["robots"] = table["robots"].map(LABELS)
paper.save_table(table, "table_sim_fidelity")
table

# %%
fig, axes = plt.subplots(1, len(runs), figsize=(3.1 * len(runs), 3.2), squeeze=False)
for ax, (name, r) in zip(axes[0], runs.items()):
    theirs = np.array([p["voxelyze"] for p in r["per_robot"]])
    ours = np.array([p["ours"] for p in r["per_robot"]])
    lo = max(1e-3, 0.5 * min(theirs.min(), ours.min()))
    hi = 2 * max(theirs.max(), ours.max(), 1e-2)
    grid = np.geomspace(lo, hi, 50)
    ax.fill_between(grid, 0.85 * grid, 1.15 * grid, color="0.9", lw=0)
    ax.plot(grid, grid, color="0.5", lw=0.8)
    top = theirs >= np.median(theirs)
    ax.scatter(theirs[~top], ours[~top], s=10, c="0.6", label="lower half")
    ax.scatter(theirs[top], ours[top], s=12, c="tab:red", label="better-moving half")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal")
    ax.set_xlabel("Voxelyze distance (voxels)")
    ax.set_title(f"{LABELS[name]}: rho {r['spearman']:.3f}, err {100 * r['median_rel_err']:.1f} %", fontsize=9)
axes[0, 0].set_ylabel("softregen.sim distance (voxels)")
axes[0, 0].legend(fontsize=7, frameon=False, loc="upper left")
fig.tight_layout()
paper.save_figure(fig, "fig_sim_fidelity")
