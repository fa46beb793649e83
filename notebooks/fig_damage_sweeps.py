# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # How much damage can a robot take? Regrowth against the share of the body removed
#
# The paper tests regeneration on seven fixed damages (six cuts of three of the seven columns,
# and in training a sphere of radius 3; Tables 2-3) and claims that differentiable training
# recovers from "severe damage", more than the six cuts. Here each target is damaged by
# removing a fraction F = 0.1 ... 0.9 of its voxels in three ways, and regrown by both methods:
#
# - `random:F`: F of the body's voxels, drawn at random (scattered holes);
# - `chunk:F`: one face-connected region of F of the body, grown from a random voxel;
# - `ball:F`: a sphere at a random voxel of the body whose radius removes about F of it (of the
#   radii that remove whole shells of voxels, the one closest to F; `damage.sphere_for_fraction`).
#
# The **differentiable** NCA (paper 4.2; `data/regen/<target>/model.pt`) grows 60 steps from its
# seed, is damaged, and regrows for 200 steps. The **evolved** regeneration NCA (paper 4.1;
# `data/regen_evolved/<target>_ff/`) regrows for 10 steps from the damaged body, starting from
# the target's own growth; it was evolved for the left cut only, so this measures how far it
# generalises. Per point 20 seeded trials give the similarity to the original (the paper's
# measure) and the share of trials regrown to >= 99 %; the first 5 are simulated
# (`softregen.sim` at the paper's 3D settings) for the locomotion recovery, the regrown body's
# distance over the original's. Last, the same body is damaged ten times over (a sphere of radius
# 3, training's damage, at a random voxel of the body), each damage followed by regrowth.
# Cached sweeps: `data/damage_sweep/<target>/` (`softregen sweep-damage`, `make -f data.mk
# damage-sweeps`); at `SCALE=tiny` a toy sweep of toy models.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from softregen import damage_sweep, metrics, render

sweeps = paper.load_damage_sweeps(SCALE)  # target -> trials, repeat, examples, summary, paper
KIND_TITLES = {"random": "random voxels (random:F)", "chunk": "one connected chunk (chunk:F)",
               "ball": "a sphere on the body (ball:F)"}
COLOURS = dict(zip(sweeps, ("tab:blue", "tab:orange", "tab:green", "tab:red")))
STYLES = {"differentiable": "-", "evolved": "--"}


def label(name, method):
    stands = f" ({sweeps[name]['paper']})" if sweeps[name].get("paper") and name != "toy" else ""
    return f"{name}{stands}, {paper.METHOD_LABELS[method]}"


def ci_curve(frame, x, y):
    """Mean of ``y`` per ``x`` with its 95 % bootstrap CI (resampling trials, 2000 times, seeded)."""
    rows = []
    for v, g in frame.groupby(x):
        vals = g[y].dropna().to_numpy()
        if len(vals):
            rows.append((v, *metrics.bootstrap_ci(vals, seed=0), len(vals)))
    return pd.DataFrame(rows, columns=[x, "mean", "low", "high", "n"])


# %% [markdown]
# ## Similarity, share regrown and walking against the fraction removed
#
# One column per damage kind; one line per target (colour) and method (solid differentiable,
# dashed evolved), the mean over trials with its 95 % bootstrap band. The top row is the
# similarity after regrowth (the damaged body's, before regrowth, dotted grey for the first
# target's differentiable trials); the middle row the share of trials regrown to >= 99 %; the
# bottom row the locomotion recovery of the simulated trials (5 per point).

# %%
kinds = [k for k in damage_sweep.SWEEP_KINDS if any(k in set(s["trials"]["kind"]) for s in sweeps.values())]
fig, axes = plt.subplots(3, len(kinds), figsize=(5.2 * len(kinds), 11), sharex=True, squeeze=False)
for name, s in sweeps.items():
    t = s["trials"].assign(regrown=lambda d: (d["similarity"] >= damage_sweep.REGROWN).astype(float))
    for j, kind in enumerate(kinds):
        for method, g in t[t["kind"] == kind].groupby("method", sort=False):
            for i, col in enumerate(("similarity", "regrown", "locomotion")):
                if col not in g:
                    continue
                c = ci_curve(g, "fraction", col)
                ax = axes[i, j]
                ax.plot(c["fraction"], c["mean"], STYLES[method], color=COLOURS[name], marker=".",
                        label=label(name, method) if i == 0 and j == 0 else None)
                ax.fill_between(c["fraction"], c["low"], c["high"], color=COLOURS[name], alpha=0.15, lw=0)
            if name == next(iter(sweeps)) and method == "differentiable":
                c = ci_curve(g, "fraction", "similarity_damaged")
                axes[0, j].plot(c["fraction"], c["mean"], ":", color="grey", label="damaged, before regrowth"
                                if j == 0 else None)
for j, kind in enumerate(kinds):
    axes[0, j].set_title(KIND_TITLES[kind])
    axes[0, j].axhline(damage_sweep.REGROWN, color="k", lw=0.6, ls=":")
    axes[2, j].axhline(damage_sweep.WALKS, color="k", lw=0.6, ls=":")
    axes[2, j].set_xlabel("fraction of the body removed")
axes[0, 0].set_ylabel("similarity to the original")
axes[1, 0].set_ylabel("share of trials regrown to >= 99 %")
axes[2, 0].set_ylabel("locomotion recovery (regrown / original)")
axes[0, 0].legend(fontsize=7, loc="lower left")
fig.tight_layout()
paper.save_figure(fig, "fig_damage_sweeps")

# %% [markdown]
# ## Damaged again and again
#
# Ten rounds (two at `SCALE=tiny`) of sphere damage, each followed by regrowth; the similarity
# after each round's regrowth, mean over 20 trials with its 95 % bootstrap band.

# %%
fig, ax = plt.subplots(figsize=(7, 4.2))
for name, s in sweeps.items():
    for method, g in s["repeat"].groupby("method", sort=False):
        c = ci_curve(g, "round", "similarity")
        ax.plot(c["round"], c["mean"], STYLES[method], color=COLOURS[name], marker=".", label=label(name, method))
        ax.fill_between(c["round"], c["low"], c["high"], color=COLOURS[name], alpha=0.15, lw=0)
repeat_spec = next(iter(sweeps.values()))["summary"]["provenance"]["config"]["repeat"]
ax.set_xlabel(f"round of damage and regrowth ({repeat_spec})")
ax.set_ylabel("similarity to the original")
ax.axhline(damage_sweep.REGROWN, color="k", lw=0.6, ls=":")
ax.legend(fontsize=7)
fig.tight_layout()
paper.save_figure(fig, "fig_damage_repeated")

# %% [markdown]
# ## Bodies at 30 %, 60 % and 90 % removed: damaged and regrown
#
# Trial 0 of each point: per target the original, then for each damage kind and fraction the
# damaged body and what each method regrew from it.

# %%
shown = ("0.3", "0.6", "0.9")
for name, s in sweeps.items():
    ex = s["examples"]["bodies"]
    methods = list(ex)
    cols = [(k, f) for k in kinds for f in shown if f in ex[methods[0]][k]]
    fig = plt.figure(figsize=(1.9 * (len(cols) + 1), 2.0 * 2 * len(methods)))
    rows = len(methods) * 2
    ax = fig.add_subplot(rows, len(cols) + 1, 1, projection="3d")
    render.voxels(ax, np.array(s["examples"]["target"], np.uint8), title=f"{name}\noriginal")
    for r, method in enumerate(methods):
        for c, (k, f) in enumerate(cols):
            for w, which in enumerate(("damaged", "regrown")):
                m = np.array(ex[method][k][f][which], np.uint8)
                ax = fig.add_subplot(rows, len(cols) + 1, (2 * r + w) * (len(cols) + 1) + c + 2, projection="3d")
                sim = np.mean(m == np.array(s["examples"]["target"]))
                render.voxels(ax, m, title=f"{k}:{f} {which}\n{method[:4]}. {100 * sim:.0f} %")
    fig.tight_layout()
    paper.save_figure(fig, f"fig_damage_strip_{name}")

# %% [markdown]
# ## Table: how much damage each target survives
#
# Per target, method and damage kind: the largest fraction at which the median trial still
# regrows to >= 99 % (`regrown`), and at which it also walks >= 90 % as far as the original
# (`regrown and walking`, the median of the 5 simulated trials), each counted up to the first
# fraction that fails (0 when 0.1 already fails); beside them the median similarity at 30 %, 60 %
# and 90 % removed, and the mean similarity after the last round of repeated damage.

# %%
rows = []
for name, s in sweeps.items():
    rep = damage_sweep.repeat_final(s["repeat"]).set_index("method")
    for r in damage_sweep.table(s["trials"]).to_dict(orient="records"):
        rows.append({"target": name, "paper": s.get("paper"), "method": r["method"], "kind": r["kind"],
                     "regrown": r["largest_regrown"], "regrown and walking": r["largest_regrown_and_walking"],
                     **{f"median sim. at {f}": r.get(f"median_similarity_{f}") for f in shown},
                     "after repeats": rep.loc[r["method"], "mean_similarity"]})
table = pd.DataFrame(rows)
paper.save_table(table, "table_damage_sweeps")
table

# %% [markdown]
# ## Speed
#
# Trials per second of the batched regrowth (all trials of a point in one NCA forward; the
# evolved NCA's genome repeated over the trials), and each sweep's wall time, on the shared
# 2-core machine beside the background runs.

# %%
speed = pd.DataFrame([{"target": name, "method": m, **v, "sweep wall s": s["summary"]["units_wall_s"]}
                      for name, s in sweeps.items() for m, v in s["summary"]["regrowth_speed"].items()])
speed

# %% [markdown]
# ## Reading
#
# The paper claims that its differentiable NCAs recover from "severe" and "extreme" damage
# (Fig. 1 caption, section 4.2.1), having tested six cuts of 3 of the 7 columns (about a third to
# a half of each body) after training on radius-3 spheres. The cached sweeps (20 trials per
# point, seed 0) **agree, and go much further**: for every target the median trial of the
# differentiable NCA regrows to >= 99 % with up to 80-90 % of the body removed, whichever way
# it is removed (biped 0.9 / 0.9 / 0.9 for random / chunk / sphere, tripod 0.9 / 0.9 / 0.8,
# multiped 0.8 / 0.9 / 0.9), and after ten rounds of sphere damage the similarity is still
# 99.6 % (biped), 99.5 % (tripod) and 98.8 % (multiped). The NCA grows the whole body from one
# cell, so it seems that any living remnant serves as a seed; where it does fail, at the
# largest spheres (the tripod at 0.9: 35 % of trials regrown) and the multiped's scattered
# random damage (50 % at 0.9), the trials still reach 91-99 %. Walking is the stricter test: with
# the median of 5 simulated trials at >= 90 % of the original distance, counted up to the first
# failing fraction, the limits are 0.5-0.9 (biped 0.6 / 0.9 / 0.9, tripod 0.9 / 0.6 / 0.8,
# multiped 0.6 / 0.5 / 0.9): a body regrown to 99.x % can lose part of its gait to the
# one or two wrong voxels, and the medians of 5 walks dip and recover (e.g. the tripod's chunk:
# 0.86 at 0.7, 1.0 at 0.8), so these limits are rough.
#
# The evolved regeneration NCA, evolved for the left cut alone, does not generalise: no median
# trial reaches 99 % at any fraction (not even 0.1; on its own left cut it reached 94.4 % of the
# 729-cell grid, 88 % of the 343 cells here). Its mean similarity falls from 0.82-0.88 at 10 %
# removed to 0.55-0.68 at 90 %; up to 20-40 % removed (by target) its 10 steps leave the body
# *less* like the original than the damage did (biped random:0.1: 0.94 damaged, 0.83 regrown),
# and the regrown bodies walk 5-49 % as far as the original (means per point). After ten rounds
# it is at 54-69 %.
# `reading` below states the same from the table of whatever sweeps are loaded.

# %%
def reading(table: pd.DataFrame) -> str:
    out = []
    for (name, method), g in table.groupby(["target", "method"], sort=False):
        parts = ", ".join(f"{k} {v:g}" if v else f"{k} none" for k, v in zip(g["kind"], g["regrown"]))
        out.append(f"{name}, {method}: median trial regrows to >= 99 % up to {parts} removed; "
                   f"after the repeats {100 * g['after repeats'].iloc[0]:.1f} %")
    return "\n".join(out)


print(reading(table))
