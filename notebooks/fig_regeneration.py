# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Regeneration after severe damage (paper Fig. 8)
#
# Each body is grown from the seed for 60 steps, cut (three of the seven columns along one
# axis removed: type empty, alive and hidden channels zero; `softregen.damage` names which
# array axis each cut is) and left to the NCA for 200 steps. Top: the damaged body and the
# regrowth at a few steps, for two cuts per body (regrown from the cached model with the
# evaluation's seeds). Bottom: the similarity to the target during regrowth for all six cuts,
# mean and range over the cached evaluation's trials (`data/regen/<body>/eval.json`).

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import torch

from softregen import damage, render
from softregen.nca import seed_state, types

torch.set_num_threads(1)  # the grids are tiny: one thread is fastest, and far faster on a busy machine

runs = paper.regen_runs(SCALE)  # name -> run folder
regen = paper.load_regen(SCALE)  # name -> paper.RegenRun
evals = {name: r.eval for name, r in regen.items()}
models = {name: r.model for name, r in regen.items()}
SHOWN_CUTS = ("left", "top")

# %%
for name, (model, payload) in models.items():
    ev = evals[name]
    target = payload["target"]
    gen = torch.Generator().manual_seed(ev["seed"])
    with torch.no_grad():
        grown = model(seed_state(target.shape, model.config, generator=gen, cell=payload["seed_cell"])[None],
                      ev["grow_steps"], generator=gen)
    n_regrow = ev["regrow_steps"]
    shows = sorted({1, 5, 10, 50, n_regrow} & set(range(1, n_regrow + 1)))
    fig = plt.figure(figsize=(2.0 * (len(shows) + 2), 2.3 * len(SHOWN_CUTS)))
    for row, cut in enumerate(SHOWN_CUTS):
        x = damage.apply(grown, damage.cut_mask(target.shape, cut))
        hist = {0: types(x[0], model.config)}
        with torch.no_grad():
            for t in range(1, n_regrow + 1):
                x = model(x, 1, generator=gen)
                if t in shows:
                    hist[t] = types(x[0], model.config)
        panels = [target, hist[0]] + [hist[t] for t in shows]
        titles = ["target", f"{cut} cut"] + [f"+{t} steps" for t in shows]
        for i, (m, title) in enumerate(zip(panels, titles)):
            ax = fig.add_subplot(len(SHOWN_CUTS), len(panels), row * len(panels) + i + 1, projection="3d")
            render.voxels(ax, m, title=title)
    fig.suptitle(f"{name}: regeneration after cuts", y=1.0)
    paper.save_figure(fig, f"fig_regeneration_{name}")

# %%
fig, axes = plt.subplots(1, len(evals), figsize=(4.2 * len(evals), 3.2), squeeze=False, sharey=True)
for ax, (name, ev) in zip(axes[0], evals.items()):
    for cut, v in ev["damage"].items():
        sims = np.array(v["similarity"])
        line, = ax.plot(v["steps"], sims.mean(1), label=cut)
        ax.fill_between(v["steps"], sims.min(1), sims.max(1), color=line.get_color(), alpha=0.15)
    ax.set_title(name)
    ax.set_xlabel("steps after the cut")
axes[0][0].set_ylabel("similarity to target")
axes[0][0].legend(frameon=False, ncol=2)
fig.tight_layout()
paper.save_figure(fig, "fig_regeneration")

# %% [markdown]
# ## Regrowth in 3D
# Each body grown from its seed, cut on the left and regrown, as an animation to turn around
# (press play or drag the slider; the caption gives the similarity to the target). The runs use
# seed 0, as `softregen regrow MODEL --damage left` and `softregen view MODEL --damage left` do.

# %%
from softregen import view

view.notebook_mode()

for name, (model, payload) in models.items():
    states, labels, ticks = view.regrowth_history(model, payload["target"], "left", seed=0,
                                                  cell=payload["seed_cell"], every=5 if SCALE != "tiny" else 2,
                                                  grow_steps=evals[name]["grow_steps"],
                                                  regrow_steps=evals[name]["regrow_steps"])
    fig = view.regrowth_figure(states, labels, ticks=ticks, title=name)
    fig.update_layout(height=480)
    fig.show()
