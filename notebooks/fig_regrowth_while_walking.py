# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Regrowth while walking: a robot cut in mid-stride regrows its body as it moves
#
# In the paper, as in every system like it, damage and regrowth happen off-line: the body is
# cut, the NCA regrows it on its grid, and the regrown body is simulated from rest (section 4.2,
# Table 2). Here the two run together, in one simulation whose body changes while it runs
# (`softregen.sim.live`). Each target, grown by its differentiable NCA
# (`data/regen/<target>/model.pt`, 60 steps from the seed), walks at the paper's 3D settings;
# after 10 actuation cycles of walking (t = 0.3 s) one of the paper's six cuts strikes the body
# and the NCA's state at once; from then on the NCA takes one step per quarter actuation cycle,
# and after each step the body becomes the NCA's body: cells that came alive are placed against
# their neighbours where those are at that moment, moving with them, and cells that died are
# taken away. 200 NCA steps (the paper's regrowth) take 1.25 s of walking.
#
# Speed is the distance the centre of mass travels per actuation cycle (25 ms), in voxel
# lengths. The simulated body is the piece of the NCA's body that walks: a cut that splits the
# body leaves the smaller pieces behind as debris, and what the NCA grows back joins the body.
# A new voxel's links form where they are within 15 % of their rest length (a contracting
# muscle strains 14 %); the others wait until their voxels come that close.
# Cached walks: `data/walk_regrow/<target>.json` (`softregen walk-regrow`, `make -f data.mk
# walk-regrow`); at `SCALE=tiny` a toy model's walk.

# %% tags=["parameters"]
from softregen import paper

SCALE = paper.scale()

# %%
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from IPython.display import Image, display

from softregen import walk_regrow

walks = paper.load_walk_regrow(SCALE)  # target -> the walk-regrow record, "paper", "gif"
CUT_COLOURS = dict(zip(("left", "right", "top", "bottom", "front", "back"),
                       ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")))

# %% [markdown]
# ## Speed against time
#
# One panel per target; one line per cut (its speed per cycle), the grey band the speed before
# the damage (its mean over the cycles of walking, dashed, and 90 % of it, dotted). The vertical
# line is the damage; each cut's marker on the time axis is the moment its body is 99 % like the
# target again (the paper's similarity, over the whole grid). Below, the similarity per NCA step,
# and the body's tilt at each cycle's end (degrees between the world's up and the mean of its
# voxels' up axes: 90 is a body on its side).

# %%
fig, axes = plt.subplots(3, len(walks), figsize=(5.4 * len(walks), 8.6), squeeze=False, sharex="col",
                         gridspec_kw=dict(height_ratios=(2.2, 1, 1)))
for col, (name, w) in enumerate(walks.items()):
    ax, axs, axt = axes[0, col], axes[1, col], axes[2, col]
    t = np.asarray(w["cycle_end"])
    for r in w["robots"]:
        c = CUT_COLOURS.get(r["damage"], "k")
        ax.plot(t, r["speed"], color=c, lw=1.3, label=r["damage"])
        ts = np.asarray(w["nca_times"])
        axs.plot(ts, 100 * np.asarray(r["similarity"]), color=c, lw=1.1)
        axt.plot(t, r["tilt"], color=c, lw=1.1)
        if r.get("time_to_similar") is not None:
            ax.plot(w["damage_time"] + r["time_to_similar"], 0, marker="^", color=c, ms=7, clip_on=False)
    before = np.mean([r["speed_before"] for r in w["robots"] if not r["diverged"]])
    ax.axhline(before, color="0.4", ls="--", lw=1)
    ax.axhline(0.9 * before, color="0.4", ls=":", lw=1)
    for a in (ax, axs, axt):
        a.axvline(w["damage_time"], color="k", lw=1)
    ax.set_title(f"{name} ({w['paper']})" if name != "toy" else "toy model")
    ax.set_ylabel("speed (voxel lengths per cycle)")
    ax.set_ylim(bottom=0)
    axs.set_ylabel("similarity (%)")
    axs.axhline(99, color="0.6", lw=0.8)
    axt.set_ylabel("tilt (degrees)")
    axt.set_ylim(0, 180)
    axt.set_xlabel("time (s)")
axes[0, 0].legend(title="cut", fontsize=8, ncol=2)
fig.tight_layout()
paper.save_figure(fig, "fig_regrowth_while_walking")
plt.show()

# %% [markdown]
# ## Before, just after, regrown
#
# Per target and cut: the speed before the damage (mean over the cycles from the third to the
# damage), just after it (the first two cycles) and once regrown (the last ten cycles), in voxel
# lengths per cycle and as a share of the speed before; the final body simulated from rest, as
# the paper does, against the grown body; the tilt before the damage and at the end, and when
# the body fell (45 degrees off its tilt at the damage); the links still waiting to form at the
# end; the time after the damage at which the body is 99 % like its target again, and after
# which the mean speed over four cycles stays at 90 % of the speed before (blank: not within the
# run).

# %%
table = pd.concat([walk_regrow.summary_table(w, name) for name, w in walks.items()], ignore_index=True)
table = table.drop(columns=["diverged"]) if not table["diverged"].any() else table
paper.save_table(table, "table_regrowth_while_walking")
table

# %% [markdown]
# ## Regrowing four times as fast
#
# Most bipeds and tripods fall while they are still regrowing. The same walks with 16 NCA steps
# a cycle instead of 4 (the 200 steps in 0.5 s; `data/walk_regrow/fast/`): a body that is whole
# again 0.04-0.05 s after the cut, before it has tipped over. Per target and cut, the speed once
# regrown as a share of the speed before, and whether the body fell, at both rates.

# %%
fast = paper.load_walk_regrow(SCALE, variant="fast")
rows = []
for name in walks:
    if name not in fast:
        continue
    for slow_r, fast_r in zip(walks[name]["robots"], fast[name]["robots"]):
        rows.append({"target": name, "damage": slow_r["damage"],
                     "regrown %, 4 a cycle": 100 * (slow_r.get("regrown_ratio") or 0),
                     "fell, 4 a cycle": slow_r.get("time_to_fall") is not None,
                     "regrown %, 16 a cycle": 100 * (fast_r.get("regrown_ratio") or 0),
                     "fell, 16 a cycle": fast_r.get("time_to_fall") is not None,
                     "99 % similar after, s (16 a cycle)": fast_r.get("time_to_similar")})
rates = pd.DataFrame(rows)
paper.save_table(rates, "table_regrowth_while_walking_rates")
print(rates.groupby("target", sort=False)[["fell, 4 a cycle", "fell, 16 a cycle"]].sum()
      .rename(columns=lambda c: c.replace("fell", "robots that fell")))
rates

# %% [markdown]
# ## A robot healing in mid-stride
#
# The first target's walk after the left cut (80 frames over the run): walking, the cut, and the
# body regrowing while it goes; the GIF is written by the walk itself, beside its record. `softregen walk-regrow MODEL --damage left --out walk.html`
# writes the same as an interactive view.

# %%
name, w = next(iter(walks.items()))
if w.get("gif") is not None and w["gif"].exists():  # made with the walk (data/walk_regrow/<target>_left.gif)
    print(w["gif"])
    display(Image(filename=str(w["gif"])))

# %% [markdown]
# ## Reading
#
# What this adds to the paper: the paper shows that a cut body regrows (Table 3) and that the
# regrown body, simulated from rest, walks again (Table 2). It does not ask whether a robot can
# heal while it lives. The cached walks (seed 0) say that the **body** heals just as fast in
# mid-stride: after every cut of every target the NCA's body is 99 % like the target again
# 0.15-0.20 s (6-8 cycles, 24-32 NCA steps) after the cut, and the final bodies, simulated from
# rest as the paper does, walk 90-103 % as far as the grown ones. The **robot** does not always
# heal: a biped or tripod cut in half often loses its balance before the regrowth is through,
# and a regrown body lying on its side does not get up. 10 of the 12 biped and tripod walks
# fall (45 degrees off their tilt at the cut): 8 within 0.1 s of the cut, while the body is
# still regrowing, the biped's left cut at 0.25 s and the tripod's back cut at 0.95 s, after
# the body was whole again; they end at 2-64 % of their speed. The biped after its bottom cut
# leans 38 degrees and walks 33 %; the tripod after its left cut stays upright and walks 98 %
# as fast. The multiped,
# which tips onto its side in its first cycles and walks that way (72 degrees before the cut),
# has no balance to lose: it walks 75-117 % as fast once regrown, its speed back at 90 % for
# good 0.30-1.20 s after the cut for 5 of 6 cuts. Regrowth in the paper's sense is solved by
# its NCAs; recovery while walking also needs a body that stays on its feet while it heals, or
# a controller that stands it up again: neither is in the paper's robots.
#
# Healing faster helps where the fall is slower than the healing. Regrowing four times as fast
# (99 % similar 0.04-0.05 s after the cut), the tripod falls after 2 of its 6 cuts instead of 5,
# and walks 69-122 % as fast after the other four; the multiped walks 102-110 % after every cut.
# The biped still falls after 5 of 6 (most within 0.05 s of the cut, faster than even this
# regrowth), though two of those, regrown on their side, walk 115-121 % as fast that way.
#
# `reading` states what the loaded walks show, target by target.

# %%
def reading(table: pd.DataFrame) -> str:
    out = []
    for name, g in table.groupby("target", sort=False):
        back = g["to 90 % speed, s"].dropna()
        sim = g["to 99 % similar, s"].dropna()
        out.append(f"{name}: walking {g['before'].mean():.2f} voxel lengths per cycle before the cut; just after it "
                   f"{g['just after %'].min():.0f}-{g['just after %'].max():.0f} % of that, regrown "
                   f"{g['regrown %'].min():.0f}-{g['regrown %'].max():.0f} %; 99 % similar again after "
                   f"{sim.min():.2f}-{sim.max():.2f} s for {len(sim)} of {len(g)} cuts; 90 % of the speed back "
                   f"for {len(back)} of {len(g)} cuts"
                   + (f", after {back.min():.2f}-{back.max():.2f} s" if len(back) else ""))
    return "\n".join(out)


print(reading(table))
