# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Soft robots evolved for regeneration (paper Fig. 5)
#
# For each body: the original, the body with its left side removed, and the body the evolved
# regeneration NCA regrew in 10 steps (top rows); the development of the regrowth step by
# step; and the GA's fitness (matched cells of the 9x9x9 grid) over generations. Cached runs
# are `data/regen_evolved/<body>/` (`softregen regen-evolve`) for the bodies
# `softregen.paper.regen_targets` matches to the paper's Biped, Tripod and Multiped; at
# `SCALE=tiny` a toy run.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np

from softregen import growth, render

runs = paper.load_evolved_regen(SCALE, locomotion=False)  # name -> paper.EvolvedRegenRun
results = {name: r.result for name, r in runs.items()}

# %% [markdown]
# ## Original, damaged, regrown, and the regrowth over its 10 steps

# %%
steps_shown = (0, 2, 4, 6, 8, 10)
fig = plt.figure(figsize=(2.0 * (3 + len(steps_shown)), 2.3 * len(results)))
for row, (name, res) in enumerate(results.items()):
    r = runs[name]
    dev = growth.grow(res["genome"][None], r.config.growth_config(), history=True,
                      start=(r.damaged, res["start_alpha"]))
    stands = f" ({r.paper})" if r.paper else ""
    panels = [(r.target, f"{name}{stands}\noriginal"), (r.damaged, "damaged (left)"),
              (r.regrown, f"regrown {100 * r.similarity:.1f} %")]
    panels += [(dev.types[0, s], f"step {s}") for s in steps_shown]
    for col, (m, title) in enumerate(panels):
        ax = fig.add_subplot(len(results), len(panels), row * len(panels) + col + 1, projection="3d")
        render.voxels(ax, m, title=title)
fig.tight_layout()
paper.save_figure(fig, "fig_evolved_regeneration")

# %% [markdown]
# ## Fitness over generations

# %%
fig, ax = plt.subplots(figsize=(5, 3.2))
for name, res in results.items():
    g = res["generations"]
    ax.plot(g["generation"], g["best"], label=f"{name} best")
    ax.plot(g["generation"], g["mean"], ls="--", alpha=0.6, label=f"{name} mean")
ax.axhline(int(next(iter(results.values()))["grid_cells"]), color="k", lw=0.6)
ax.set_xlabel("generation"); ax.set_ylabel("matched cells (of 729)")
ax.legend(fontsize=7)
paper.save_figure(fig, "fig_evolved_regeneration_fitness")
