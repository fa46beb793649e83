# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Fig. 3: evolving 2D soft robots
#
# Growth NCAs (feed-forward and LSTM) evolved by the GA so that the 7x7 sheet they grow from
# one soft cell travels far (paper section 3.1). Panels: (a) the development of an evolved
# robot over 10 growth steps; (b) fitness over generations, mean over independent runs with a
# bootstrapped 95 % confidence interval, feed-forward vs recurrent; (c) evolution against
# random genomes on one longer run; (d) the evolved robots moving.
#
# At `SCALE=cached` the runs are read from `data/evolution/`: panels (b) and (d) use the
# campaign of the paper's design (`make -f data.mk paper-fig3b`, `softregen.campaign`: 10
# feed-forward and 10 LSTM runs of 300 x 500, `2d_<network>_p300_g500_s<seed>`), as many of its
# runs as are made so far (the legend and the table say how many; `data/MANIFEST.md` how long
# they took); panels (a) and (c) use its seed-0 feed-forward run. At `SCALE=tiny` four toy runs
# with a very short simulated time are made in a scratch folder (a quick check of the code, not
# the figure).

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from softregen import render

REBUILD = "make -f data.mk paper-fig3b"
LONG_RUNS = ("2d_ff_p300_g500_s0", "demo_2d_ff_p50_g30_s0")  # for (a) and (c), first finished one
NETWORKS = {"ff": "feed forward", "lstm": "recurrent (LSTM)"}
COLOURS = {"ff": "tab:blue", "lstm": "tab:red"}

# The campaign's runs, finished or not (the curves' means are over the finished ones).
runs = paper.load_campaign("fig3b", SCALE, name="fig_evolution_2d", networks=NETWORKS,
                           population=6, generations=3, sim_time=0.03, settle_time=0.02)
if SCALE == "tiny":
    root = runs[0].path.parent
    demo = runs[0]  # 2d_ff_s0
else:
    root = paper.data_dir() / "evolution"
    finished = [root / n for n in LONG_RUNS if (root / n / "best_trajectory.npz").exists()]
    demo = paper.load_evolution_run(finished[0] if finished else root / LONG_RUNS[-1])
pd.DataFrame([{"run": r.path.name, "network": r.config.network, "seed": r.seed,
               "population": r.config.population, "generations done": len(r.generations),
               "of": r.config.generations, "best fitness": r.generations["best_so_far"].iloc[-1]}
              for r in runs])

# %% [markdown]
# ## (a) Development of an evolved robot
# The best robot of the long run, from the single soft seed cell (step 0) to step 10.

# %%
g = int(demo.best["best_generation"])
fig = plt.figure(figsize=(13, 1.9))
render.development_strip(fig, list(demo.best["history_types"]))
fig.legend(handles=render.legend_handles(), loc="lower center", ncol=4, fontsize=8,
           bbox_to_anchor=(0.5, -0.12), frameon=False)
fig.suptitle(f"(a) development of the best robot ({demo.path.name}, generation {g}, "
             f"fitness {demo.best['fitness'][g]:.2f})", fontsize=10, y=1.05)
paper.save_figure(fig, "fig3a_development_2d")

# %% [markdown]
# ## (b) Fitness over generations: feed forward vs recurrent
# Best fitness so far (distance in voxel lengths): every run thin, and the mean over each
# network's finished runs with its 95 % bootstrap band (10,000 resamples of the runs). The table's
# last row compares the two at the last generation (feed forward minus LSTM: the difference of
# means with its bootstrap CI and a Mann-Whitney U p-value) and reads the paper's finding by the
# CI: the paper found the LSTM "slightly" fitter over ten runs each (section 3.1). With fewer
# than five finished runs a side the comparison is not resolved (`softregen.comparison`).

# %%
paper.fitness_figure(runs, NETWORKS, COLOURS, "fig3b_fitness_2d", title="(b) 2D fitness, mean and 95% CI",
                     paper_better="lstm", paper_runs=10)

# %% [markdown]
# ## (c) Evolution against random genomes
# Generation 0 is a sample of random genomes (weights N(0, 1) x 0.1); the best robot evolution
# finds is compared with the best and the median of that random sample.

# %%
t = demo.generations
random_best, random_median = t["best"].iloc[0], t["median"].iloc[0]
fig, ax = plt.subplots(figsize=(5.5, 3.4))
ax.plot(t["generation"], t["best"], color="k", label="best")
ax.plot(t["generation"], t["mean"], color="tab:gray", label="mean")
ax.fill_between(t["generation"], t["q25"], t["q75"], color="tab:gray", alpha=0.25, lw=0, label="25-75 %")
ax.axhline(random_best, color="tab:orange", ls="--", lw=1,
           label=f"best of {demo.config.population} random genomes")
ax.axhline(random_median, color="tab:orange", ls=":", lw=1, label="median random genome")
ax.set_xlabel("generation")
ax.set_ylabel("fitness (voxel lengths)")
ax.set_title(f"(c) {demo.path.name}: population {demo.config.population}, "
             f"{len(t)} generations", fontsize=10)
ax.legend(fontsize=7, loc="lower right")
paper.save_figure(fig, "fig3c_evolution_vs_random_2d")
pd.DataFrame([{"run": demo.path.name, "random best": random_best, "random median": random_median,
               "evolved best": t["best"].iloc[-1],
               "evolved / random best": t["best"].iloc[-1] / random_best if random_best > 0 else np.nan}])

# %% [markdown]
# ## (d) Every run's best robot
# The best sheet of each run (feed forward first, then LSTM), its seed and best fitness.

# %%
paper.best_robots_gallery(runs, NETWORKS, "fig3d_best_robots_2d", title="(d) each run's best robot, 2D")

# %% [markdown]
# ## (d) The evolved robots moving
# Top view of each run's best robot at five evenly spaced moments after the settle time
# (lightest first), from `softregen grow RUN --trajectory`. The robots move a few voxel
# lengths at most, so the frames are drawn side by side, each shifted right by the body's
# width plus three voxels on top of its real displacement.

# %%
with_traj = [r for r in runs if r.has_trajectory][:5]
if not with_traj:
    raise paper.CacheError(f"no best_trajectory.npz under {root}; rebuild them with: {REBUILD}")
fig, axes = plt.subplots(len(with_traj), 1, figsize=(7, 1.9 * len(with_traj)), squeeze=False)
for ax, r in zip(axes[:, 0], with_traj):
    tr = r.trajectory()
    tr.draw(ax, view="top", size=18, title=f"{r.name}: distance {tr.distance:.2f} voxel lengths in "
                                           f"{tr.t[-1] - tr.settle_time:.2f} s (frames spaced apart)")
fig.tight_layout()
paper.save_figure(fig, "fig3d_locomotion_2d")
