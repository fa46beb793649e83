# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Growth from a single cell (paper Fig. 7)
#
# Each trained regeneration NCA grows its target body from the seed (one soft cell at the grid
# centre, hidden channels random in [0, 1)). The strips show the morphology (argmax of the type
# logits) after selected steps; the curves show the similarity to the target (fraction of the
# grid's cells of the right type, empty included) over the first steps, for every trial of the
# cached evaluation (`data/regen/<body>/eval.json`). The strip is regrown from the cached model
# with the evaluation's first seed (a few hundred milliseconds).

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import torch

from softregen import render
from softregen.nca import seed_state, types

torch.set_num_threads(1)  # the grids are tiny: one thread is fastest, and far faster on a busy machine

runs = paper.load_regen(SCALE)
evals = {name: r.eval for name, r in runs.items()}
models = {name: r.model for name, r in runs.items()}

# %%
for name, (model, payload) in models.items():
    ev = evals[name]
    steps = ev["grow_steps"]
    shows = sorted({0, 1, 2, 5, 10, 20, 40, steps} & set(range(steps + 1)))
    gen = torch.Generator().manual_seed(ev["seed"])
    x = seed_state(payload["target"].shape, model.config, generator=gen, cell=payload["seed_cell"])[None]
    hist = [types(x[0], model.config)]
    with torch.no_grad():
        for _ in range(steps):
            x = model(x, 1, generator=gen)
            hist.append(types(x[0], model.config))
    fig = plt.figure(figsize=(2.0 * (len(shows) + 1), 2.4))
    render.development_strip(fig, [hist[s] for s in shows] + [payload["target"]],
                             titles=[f"step {s}" for s in shows] + ["target"])
    fig.suptitle(f"{name}: growth from one cell", y=1.02)
    paper.save_figure(fig, f"fig_growth_nca_{name}")

# %%
fig, ax = plt.subplots(figsize=(5, 3.2))
for name, ev in evals.items():
    sims = np.array(ev["growth"]["similarity"])          # (steps + 1, trials)
    line, = ax.plot(ev["growth"]["steps"], sims.mean(1), label=name)
    ax.fill_between(ev["growth"]["steps"], sims.min(1), sims.max(1), color=line.get_color(), alpha=0.2)
ax.set_xlabel("NCA step from the seed")
ax.set_ylabel("similarity to target")
ax.legend(frameon=False)
paper.save_figure(fig, "fig_growth_nca")

# %%
for name, ev in evals.items():
    g = ev["growth"]
    exact = [s for s in g["first_exact_step"] if s is not None]
    print(f"{name}: after {ev['grow_steps']} steps similarity {np.mean(g['final']):.4f} "
          f"(min {np.min(g['final']):.4f}); exact match in {len(exact)}/{ev['trials']} trials"
          + (f", first at step {min(exact)}" if exact else ""))

# %% [markdown]
# ## The targets in 3D
# Each target body in a scene of its own: drag to turn it, scroll to zoom.

# %%
from softregen import view

view.notebook_mode()

view.gallery_figure([payload["target"] for _, payload in models.values()], list(models))
