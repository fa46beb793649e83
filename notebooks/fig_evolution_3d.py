# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Fig. 4: evolving 3D soft robots
#
# Growth NCAs evolved to grow 7x7x7 robots (on a 9x9x9 grid) that travel far, with the
# paper's voxel cost: fitness = distance - 0.0583 per voxel (section 3.2). Panels: (a) the
# development of an evolved robot; (b) fitness over generations, mean over runs with a
# bootstrapped 95 % CI, feed-forward vs recurrent; (c) the best grown robots and how they move;
# then a check of how much of each best robot's distance was luck (fitness is chaotic in 3D).
#
# At `SCALE=cached` the runs are read from `data/evolution/`. Panels (b) and (d) use the campaign
# of the paper's design (`make -f data.mk paper-fig4b`, `softregen.campaign`: 24 feed-forward and
# 24 LSTM runs of 100 x 300 with the voxel cost, `robust_3d_<network>_p100_g300_s<seed>`), as many
# of its runs as are made so far (the legend and the table say how many; `data/MANIFEST.md` how
# long they took). Its fitness is the project's robust one: the top 20 % of each generation
# rescored at three time-step fractions and selected on the median (`softregen.evolve.RESCORE_RULE`),
# since a single run of a chaotic hopper is luck (see the last section). The run at the paper's
# scale with the paper's single-run fitness, `3d_ff_p100_g300_s0`, gives panel (a) and comes
# first in (c). At `SCALE=tiny` four toy runs with a very short simulated time are made in a
# scratch folder (a quick check of the code, not the figure).

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from softregen import evolve, morphology, render

REBUILD = "make -f data.mk paper-fig4b"
LONG_RUNS = ("3d_ff_p100_g300_s0",)  # at the paper's scale, kept out of (b)
NETWORKS = {"ff": "feed forward", "lstm": "recurrent (LSTM)"}
COLOURS = {"ff": "tab:blue", "lstm": "tab:red"}

# The campaign's runs, finished or not (the curves' means are over the finished ones).
runs = paper.load_campaign("fig4b", SCALE, name="fig_evolution_3d", networks=NETWORKS,
                           population=4, generations=2, sim_time=0.01, settle_time=0.005)
if SCALE == "tiny":
    root = runs[0].path.parent
    long_runs = []
else:
    root = paper.data_dir() / "evolution"
    long_runs = [paper.load_evolution_run(root / n) for n in LONG_RUNS if (root / n / "best_trajectory.npz").exists()]
run_paths = [r.path for r in runs]
pd.DataFrame([{"run": r.path.name, "network": r.config.network, "seed": r.seed,
               "population": r.config.population, "generations done": len(r.generations),
               "of": r.config.generations, "best fitness": r.generations["best_so_far"].iloc[-1],
               "voxels of best": int(r.generations["best_voxels"].iloc[-1])} for r in long_runs + runs])

# %% [markdown]
# ## (a) Development of an evolved robot
# The best robot of the paper-scale run (else of all runs), from the single soft seed cell
# (step 0) to step 10. (The
# authors' code then removes voxels with no face neighbour; the simulated body is the last
# panel after that pruning.)

# %%
best_run = long_runs[0] if long_runs else max(runs, key=lambda r: r.generations["best_so_far"].iloc[-1])
g = int(best_run.best["best_generation"])
history = list(best_run.best["history_types"])
fig = plt.figure(figsize=(16, 2.2))
render.development_strip(fig, history[::2] + [best_run.best["morphology"][g]],
                         titles=[f"step {k}" for k in range(0, len(history), 2)] + ["simulated"])
fig.legend(handles=render.legend_handles(), loc="lower center", ncol=4, fontsize=8,
           bbox_to_anchor=(0.5, -0.08), frameon=False)
fig.suptitle(f"(a) development of the best robot ({best_run.path.name}, generation {g}, "
             f"fitness {best_run.best['fitness'][g]:.2f})", fontsize=10, y=1.04)
paper.save_figure(fig, "fig4a_development_3d")

# %% [markdown]
# ## (b) Fitness over generations: feed forward vs recurrent
# Best fitness so far (robust distance minus voxel cost): every run thin, and the mean over each
# network's finished runs with its 95 % bootstrap band (10,000 resamples of the runs). The table's
# last row compares the two at the last generation (feed forward minus LSTM: the difference of
# means with its bootstrap CI and a Mann-Whitney U p-value) and reads the paper's finding by the
# CI: the paper found feed forward fitter over 24 runs each (section 3.2). With fewer than five
# finished runs a side the comparison is not resolved (`softregen.comparison`).

# %%
paper.fitness_figure(runs, NETWORKS, COLOURS, "fig4b_fitness_3d", title="(b) 3D fitness, mean and 95% CI",
                     ylabel="best fitness (distance - voxel cost)", paper_better="ff", paper_runs=24)

# %% [markdown]
# ## (d) Every run's best robot, planar or three-dimensional
# The paper splits its 3D robots into a two-dimensional group, whose planar bodies evolution
# found, and a three-dimensional group (section 3.2). Our rule (`softregen.morphology.body_group`):
# a body is planar when it is one voxel thick along some axis (its bounding box is one voxel
# along x, y or z), three-dimensional otherwise. Each run's best body, with its group, and the
# counts per network over the finished runs: an unfinished run's best so far is drawn (starred)
# but counted apart, since its body may still change.

# %%
gallery = paper.best_robots_gallery(runs, NETWORKS, "fig4d_best_robots_3d", title="(d) each run's best robot, 3D")
counted = gallery["group"].where(gallery["finished"], "unfinished (not counted)")
kinds = [morphology.PLANAR, morphology.THREE_D]
groups = pd.crosstab(gallery["network"], counted).reindex(  # both groups always shown; "empty" too, should it occur
    columns=kinds + sorted(set(counted) - set(kinds)), fill_value=0).rename_axis(columns=None)
paper.save_table(groups.reset_index(), "fig4d_groups_3d")
groups

# %% [markdown]
# ## (c) The evolved robots and how they move
# Each run's best body, and a side view (x-z) of it at five moments after the settle time
# (lightest first; frames shifted right by the body's width plus three voxels on top of the
# real displacement), from `softregen grow RUN --trajectory`.

# %%
shown = [r for r in long_runs + runs if r.has_trajectory][:5]
if not shown:
    raise paper.CacheError(f"no best_trajectory.npz under {root}; rebuild them with: {REBUILD}")
fig = plt.figure(figsize=(11, 2.3 * len(shown)))
for i, r in enumerate(shown):
    tr = r.trajectory()
    ax = fig.add_subplot(len(shown), 3, 3 * i + 1, projection="3d")
    render.voxels(ax, tr.morphology, title=r.name)
    ax = fig.add_subplot(len(shown), 3, (3 * i + 2, 3 * i + 3))
    # An empty body is drawn as a note: evolution settled on it (fitness 0 beats a negative one).
    tr.draw(ax, view="side", size=8, title=f"distance {tr.distance:.2f} voxel lengths, {len(tr.material)} voxels")
fig.tight_layout()
paper.save_figure(fig, "fig4c_robots_3d")

# %% [markdown]
# ## How lucky is each best robot?
# Fitness in 3D can be chaotic: a body that hops and tumbles travels very different distances
# under the tiniest change of the simulation (the authors' Voxelyze behaves the same way; see
# `bench/fitness_chaos.py`), and evolution keeps the luckiest run. Each shown robot is
# re-simulated at five time-step fractions (0.9, 0.895, ..., 0.88: the same physics) and scored
# by the median, as `softregen evolve --fitness-ensemble 5` would score it. A walker keeps its
# distance; a robot whose evolved distance sits far above the median won on a lucky trajectory.

# %%
from softregen.sim import simulate

rows = []
for r in shown:
    body = r.best["morphology"][int(r.best["best_generation"])]
    if not body.any():
        continue
    ensemble = r.config.replace(fitness_ensemble=5).make_fitness()
    dist = np.array([float(simulate([body], ensemble.sim_config(k)).distance[0]) for k in range(ensemble.ensemble)])
    rows.append({"run": r.path.name, "voxels": int((body > 0).sum()), "evolved distance": dist[0],
                 "median of 5": float(np.median(dist)), "min": dist.min(), "max": dist.max()})
robustness = pd.DataFrame(rows).round(2)
paper.save_table(robustness, "fig4_robustness_3d")
robustness

# %% [markdown]
# ## (c) in 3D: turn the robots around
# The same best bodies, each in a scene of its own (drag to turn, scroll to zoom), then the gait
# of the first as an animation (press play or drag the slider; the view follows the body over a
# checkerboard of one-voxel squares). `softregen view RUN/best_trajectory.npz --out robot.html`
# writes the same view as one file for any browser.

# %%
from softregen import view

view.notebook_mode()

moving = [(r.name, r.trajectory()) for r in shown]
moving = [(name, tr) for name, tr in moving if not tr.empty]
if moving:
    view.gallery_figure([tr.morphology for _, tr in moving], [name for name, _ in moving]).show()
    name, tr = moving[0]
    fig = view.locomotion_figure(tr.morphology, tr.pos, tr.t, settle_time=tr.settle_time, max_frames=100,
                                 title=name)
    fig.update_layout(height=520)
    fig.show()
