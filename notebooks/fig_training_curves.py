# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Training curves of the regeneration NCAs (paper Fig. 6)
#
# Loss of pool training with damage (Algorithm 1) for each target body:
# 0.5 CE(non-empty) + 0.5 CE(empty) + IoU (+ the alive-channel term, `alive_weight` in the
# run's config), per training step, with a running mean; below it the similarity of the
# training batch after its T steps (fraction of cells whose type matches the target; the batch
# holds a fresh seed and two sphere-damaged bodies), which the cached runs stop on.
# The cached runs are under `data/regen/<body>/loss.csv` (see `data/MANIFEST.md` for their
# settings and scale); at `SCALE=tiny` a toy NCA is trained in a scratch folder. The table
# beside the curves gives the paper's training steps and minutes (section 4.2.2) for the target
# each body stands for (`softregen.paper.regen_targets`).

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import torch

from softregen import paper_values, train

runs = paper.load_regen(SCALE)
logs = {name: r.loss for name, r in runs.items()}
summaries = {name: r.summary for name, r in runs.items()}
configs = {name: r.config for name, r in runs.items()}

# %%

window = 5 if SCALE == "tiny" else 100
fig, axes = plt.subplots(2, len(logs), figsize=(4.2 * len(logs), 5.6), squeeze=False, sharey="row",
                         sharex="col")
for ax, sax, (name, log) in zip(axes[0], axes[1], logs.items()):
    ax.plot(log["step"], log["loss"], lw=0.4, alpha=0.35, color="tab:blue", label="per step")
    ax.plot(log["step"], log["loss"].rolling(window, min_periods=1).mean(), color="tab:blue",
            label=f"mean of {window}")
    # The loss of a grid whose every cell is dead (empty logit 1): a pool that collapsed sits here.
    target = torch.from_numpy(runs[name].target.astype(np.int64))
    dead = torch.zeros(1, *target.shape, 16)
    dead[..., 0] = 1.0
    aw = configs[name]["config"].get("alive_weight", 0.0)
    ax.axhline(float(train.per_sample_loss(dead, target, alive_weight=aw)["loss"]), color="grey", ls=":", lw=1,
               label="all cells dead")
    ax.set_yscale("log")
    lr = configs[name]["config"]["lr"]
    stands = f" = paper's {runs[name].paper}" if runs[name].paper else ""
    ax.set_title(f"{name}{stands}  (lr {lr:g}, {summaries[name]['steps']} steps)", fontsize=9)
    if "similarity" in log:
        sax.plot(log["step"], log["similarity"], lw=0.4, alpha=0.35, color="tab:green")
        sax.plot(log["step"], log["similarity"].rolling(window, min_periods=1).mean(), color="tab:green")
    sax.set_xlabel("training step")
axes[0][0].set_ylabel("loss")
axes[1][0].set_ylabel("batch similarity")
axes[0][0].legend(frameon=False)
fig.tight_layout()
paper.save_figure(fig, "fig_training_curves")

# %%
rows = []
for name, s in summaries.items():
    log = logs[name]
    tail = log["loss"].tail(window)
    c = configs[name]["config"]
    p = runs[name].paper
    rows.append({"body": name, "paper target": p or "", "lr": c["lr"], "alive weight": c.get("alive_weight", 0.0),
                 "grad norm": c.get("grad_norm", False), "iou": c["iou"],
                 "steps": s["steps"], "steps (paper)": paper_values.value("train-regen", p, "training steps", np.nan),
                 "step budget": c["steps"], "stop": s["stop"], "final mean loss": tail.mean(),
                 "final mean batch similarity": log["similarity"].tail(window).mean() if "similarity" in log else None,
                 "train wall (min)": s["train_wall_s"] / 60,
                 "train wall (min) (paper, GTX 1650)": paper_values.value("train-regen", p, "training minutes", np.nan),
                 "it/s": s["it_per_s"]})
table = pd.DataFrame(rows)
paper.save_table(table, "table_training_runs")
table
