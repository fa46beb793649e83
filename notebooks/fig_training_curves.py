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
# settings and scale); at `SCALE=tiny` a toy NCA is trained in a scratch folder.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import json

import matplotlib.pyplot as plt
import pandas as pd

from softregen import train

runs = paper.regen_runs(SCALE)
logs = paper.read_regen(runs, "loss.csv")
summaries = paper.read_regen(runs, "summary.json")
configs = paper.read_regen(runs, "config.json")

# %%
import numpy as np
import torch

from softregen import morphology


def _target(config_record):
    return torch.from_numpy(morphology.from_layers(config_record["target_layers"],
                                                   config_record["target_shape_zyx"]).astype(np.int64))


window = 5 if SCALE == "tiny" else 100
fig, axes = plt.subplots(2, len(logs), figsize=(4.2 * len(logs), 5.6), squeeze=False, sharey="row",
                         sharex="col")
for ax, sax, (name, log) in zip(axes[0], axes[1], logs.items()):
    ax.plot(log["step"], log["loss"], lw=0.4, alpha=0.35, color="tab:blue", label="per step")
    ax.plot(log["step"], log["loss"].rolling(window, min_periods=1).mean(), color="tab:blue",
            label=f"mean of {window}")
    # The loss of a grid whose every cell is dead (empty logit 1): a pool that collapsed sits here.
    target = _target(configs[name])
    dead = torch.zeros(1, *target.shape, 16)
    dead[..., 0] = 1.0
    aw = configs[name]["config"].get("alive_weight", 0.0)
    ax.axhline(float(train.per_sample_loss(dead, target, alive_weight=aw)["loss"]), color="grey", ls=":", lw=1,
               label="all cells dead")
    ax.set_yscale("log")
    lr = configs[name]["config"]["lr"]
    ax.set_title(f"{name}  (lr {lr:g}, {summaries[name]['steps']} steps)")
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
    rows.append({"body": name, "lr": c["lr"], "alive weight": c.get("alive_weight", 0.0),
                 "grad norm": c.get("grad_norm", False), "iou": c["iou"],
                 "steps": s["steps"], "stop": s["stop"], "final mean loss": tail.mean(),
                 "final mean batch similarity": log["similarity"].tail(window).mean() if "similarity" in log else None,
                 "train wall (min)": s["train_wall_s"] / 60, "it/s": s["it_per_s"]})
table = pd.DataFrame(rows)
paper.save_table(table, "table_training_runs")
table
