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
# step; and the GA's fitness (matched cells of the 9x9x9 grid) over generations, feed forward
# against recurrent (Fig. 5e). Cached runs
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
# ## Fitness over generations, feed forward against recurrent (Fig. 5e)
#
# Every run of each target (`paper.load_evolved_regen(every_network=True)`): the best and the
# mean matched cells per generation, feed forward solid and recurrent (LSTM) dashed. A run
# still under way shows the generations its checkpoint holds.

# %%
every = paper.load_evolved_regen(SCALE, locomotion=False, every_network=True)
by_target = {}
for name, r in every.items():
    by_target.setdefault(paper.target_of(name), []).append(r)
fig, axes = paper.panel_grid(len(by_target), 3, (4.2, 3.0), sharey=True)
styles = {"ff": "-", "lstm": "--"}
for ax, (target, rs) in zip(axes.flat, by_target.items()):
    for r in rs:
        h, net = r.history, r.config.network
        if not len(h):
            continue
        state = "" if r.finished else f", {len(h)} of {r.config.generations} gen."
        line, = ax.plot(h["generation"], h["best"], ls=styles[net], label=f"{net} best ({h['best'].max():.0f}{state})")
        ax.plot(h["generation"], h["mean"], ls=styles[net], color=line.get_color(), alpha=0.4, lw=0.8)
    ax.axhline(729, color="k", lw=0.6)
    stands = f" ({rs[0].paper})" if rs[0].paper else ""
    ax.set_title(f"{target}{stands}", fontsize=9)
    ax.set_xlabel("generation")
    ax.legend(fontsize=7, loc="lower right")
for ax in axes[:, 0]:
    ax.set_ylabel("matched cells (of 729; faint: mean)")
fig.tight_layout()
paper.save_figure(fig, "fig_evolved_regeneration_fitness")
